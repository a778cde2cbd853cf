# Local runs: snakemake --profile pipelines/dvf/profiles/local -j N
cores: 2
keep-going: true
rerun-incomplete: true
# Redo only what is missing or older than its inputs, not what an edited rule would change
# (snakemake 7 default also reruns on code/params changes); force those with -R RULE.
rerun-triggers: mtime
printshellcmds: false
show-failed-logs: true
