# Slurm cluster: snakemake --profile pipelines/dvf/profiles/slurm (Snakemake >= 7.19 native
# Slurm executor: one sbatch job per rule instance). Set the account/partition for your site
# (or pass --default-resources slurm_account=... slurm_partition=...).
slurm: true
jobs: 100
keep-going: true
rerun-incomplete: true
# Redo only what is missing or older than its inputs, not what an edited rule would change
# (snakemake 7 default also reruns on code/params changes); force those with -R RULE.
rerun-triggers: mtime
latency-wait: 60
show-failed-logs: true
default-resources:
  - runtime=30
  - mem_mb=4000
  - cpus_per_task=1
