# Defaults of the DVF dataset workflow; override with --config key=value.
cases: 10                 # case_0001 .. case_00NN, parameters drawn by fe_synth.sh sweep-list
seed: 1                   # of the random sweep
source: fe                # fe (libfem scenes) | knownwarp (the phantom's analytic warp; cheap)
grid: 64                  # learning grid N (N^3 voxels)
fixed_chest_wall: true    # hold the chest-wall surface points fixed in the LDDMM
geometry_args: ""         # extra fe_synth.sh geometry options, e.g. "--cell 18 --seed 2"
gt_args: ""               # extra gt-dvf.sh options, e.g. "--tumour-tolerance 0.5"
