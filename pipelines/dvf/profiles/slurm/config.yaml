# Slurm cluster: snakemake --profile pipelines/dvf/profiles/slurm (Snakemake >= 7.19 native
# Slurm executor: one sbatch job per rule instance). Set the account/partition for your site
# (or pass --default-resources slurm_account=... slurm_partition=...).
slurm: true
jobs: 100
keep-going: true
rerun-incomplete: true
latency-wait: 60
show-failed-logs: true
default-resources:
  - runtime=30
  - mem_mb=4000
  - cpus_per_task=1
