"""mri2mri_speed_table.py LABEL=MODEL_DIR [LABEL=MODEL_DIR ...]: the speed–accuracy table of
pipelines/mri2mri.sh runs. MODEL_DIR is OUT/vN/TAG of a finished run (its volunteer folder is the
parent). A label ending in '*' marks the default. Columns: voxel size, model mesh, FFD settings,
evaluations (stage 1 + stage 2), wall and CPU time of the search (both stages), median wall and
CPU time of one stage-2 evaluation, θ errors, Φ_MSE(θ*), and the errors of T_r (against the extra deformation, gland of
the simulated supine) and of T = T_r ∘ T_m (against the true motion, prone gland)."""
import json
import os
import statistics
import sys


def load(p):
    with open(p) as f:
        return json.load(f)


print("| config | voxel (mm) | model nodes / tets | FFD | evaluations (shape + Φ) | search wall / CPU (s) "
      "| Φ evaluation wall / CPU, median (s) | θ_breast error | θ_muscle error | Φ_MSE(θ*) (mm²) | mean \\|T_r\\| (mm) | T_r vs extra, mean (mm) | T vs truth, mean (mm) |")
print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
for arg in sys.argv[1:]:
    label, m = arg.split("=", 1)
    w = os.path.dirname(m.rstrip("/"))
    tb, tm, TB, TM = (float(x) for x in open(os.path.join(m, "theta.txt")).read().split())
    q = load(os.path.join(m, "mesh_report.json"))["quality"]
    voxel = load(os.path.join(w, "phantom", "phantom.json"))["params"]["voxel_size_mm"]
    ffd = open(os.path.join(m, "ffd.env")).readline().split("=", 1)[1].strip().strip('"')
    ffd = ffd.replace("--spacing ", "s").replace("--levels ", "L").replace("--max-iterations ", "it").replace("--metric ", "")
    shape = load(os.path.join(m, "fit-shape", "evaluations.json"))
    phi = load(os.path.join(m, "fit", "evaluations.json"))
    secs, cpus = [], []
    for r in phi:
        p = os.path.join(r["dir"], "objective.json")
        if r.get("ok") and os.path.exists(p):
            o = load(p)
            secs.append(o["fe_seconds"] + o["warp_seconds"] + o["registration_seconds"])
            if "cpu_seconds" in o:
                cpus.append(o["cpu_seconds"])
    wall = open(os.path.join(m, "fit", "wall_seconds.txt")).read().strip()
    cpu_path = os.path.join(m, "fit", "cpu_seconds.txt")
    cpu = open(cpu_path).read().strip() if os.path.exists(cpu_path) else "—"
    med = lambda xs: f"{statistics.median(xs):.0f}" if xs else "—"
    obj = load(os.path.join(m, "final", "objective.json"))
    rec = load(os.path.join(m, "final", "extra_recovery.json"))["field"]["mean_mm"]
    tot = load(os.path.join(m, "final", "total_error.json"))["field"]["mean_mm"]
    print(f"| {label} | {' × '.join(f'{v:g}' for v in voxel)} | {q['nodes']} / {q['tets']} | {ffd} | {len(shape)} + {len(phi)} "
          f"| {wall} / {cpu} | {med(secs)} / {med(cpus)} | {100 * (tb - TB) / TB:+.1f}% "
          f"| {100 * (tm - TM) / TM:+.1f}% | {obj['phi_mse_mm2']:.3g} | {obj['mean_tr_mm']:.2f} | {rec:.2f} | {tot:.2f} |")
