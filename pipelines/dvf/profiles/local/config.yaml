# Local runs: snakemake --profile pipelines/dvf/profiles/local -j N
cores: 2
keep-going: true
rerun-incomplete: true
printshellcmds: false
show-failed-logs: true
