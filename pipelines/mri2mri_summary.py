"""mri2mri_summary.py OUT_DIR TAG VOLUNTEER...: the markdown summary of pipelines/mri2mri.sh —
Table 1 (θ* vs θ_true), Table 2 (landmark distances after T_m and after T = T_r ∘ T_m),
Table 3 (T, T_m, T_r over the fibroglandular tissue, estimated and true), the registration
verification RMSE, the recovery of the extra deformation and of the total motion, timings, with
links to the figures. Every number is read from the files the tools wrote."""
import json
import os
import statistics
import sys

out, tag, volunteers = sys.argv[1], sys.argv[2], sys.argv[3:]


def load(path):
    with open(path) as f:
        return json.load(f)


def field(j):
    return j.get("field", j)


def fit_stats(m):
    rows = load(os.path.join(m, "fit", "evaluations.json"))
    ok = [r for r in rows if r.get("ok")]
    secs = []
    for r in ok:
        p = os.path.join(r["dir"], "objective.json")
        if os.path.exists(p):
            secs.append(load(p))
    return rows, ok, secs


print(f"# MRI-to-MRI experiment on phantom volunteers ({tag})\n")
print("Seed 000 (Babarenda Gamage et al.) reproduced with known truth; every number below is measured by the "
      "pipeline's tools. The acquired supine images come from a finer FE mesh than the model's.\n")
print("## Table 1: material parameters\n")
print("| volunteer | θ_breast* (Pa) | true | error | θ_muscle* (Pa) | true | error | Φ_MSE(θ*) (mm²) | mean \\|T_r\\|(θ*) (mm) "
      "| evaluations (failed) | stop | search wall (s) | search CPU (s) |")
print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
for v in volunteers:
    m = os.path.join(out, v, tag)
    tb, tm, TB, TM = (float(x) for x in open(os.path.join(m, "theta.txt")).read().split())
    fit = load(os.path.join(m, "fit", "report.json"))
    rows, ok, _ = fit_stats(m)
    wall = open(os.path.join(m, "fit", "wall_seconds.txt")).read().strip()
    cpu_path = os.path.join(m, "fit", "cpu_seconds.txt")
    cpu = open(cpu_path).read().strip() if os.path.exists(cpu_path) else "—"
    mean_tr = load(os.path.join(m, "final", "objective.json")).get("mean_tr_mm", float("nan"))
    print(f"| {v} | {tb:.1f} | {TB:.0f} | {100 * (tb - TB) / TB:+.1f}% | {tm:.1f} | {TM:.0f} | {100 * (tm - TM) / TM:+.1f}% "
          f"| {fit['residual']:.3g} | {mean_tr:.2f} | {len(rows)} ({len(rows) - len(ok)}) | {fit['details']['stop_reason']} "
          f"| {wall} | {cpu} |")

print("\n## Table 2: landmark distances to the acquired supine positions (mm)\n")
print("| volunteer | landmark | after T_m(θ*) | after T = T_r ∘ T_m |")
print("|---|---|---|---|")
for v in volunteers:
    f = os.path.join(out, v, tag, "final")
    a = load(os.path.join(f, "tre_Tm.json"))
    b = load(os.path.join(f, "tre_T.json"))

    def per(j):
        lm = j.get("landmarks", {})
        rows = lm.get("landmarks", []) if isinstance(lm, dict) else []
        # The breast landmarks (seed Table 2: six to eight inside the breast); the sternal ones fix the frame.
        return {r["name"]: r["error_mm"] for r in rows if not r["name"].startswith(("sterno", "lower_sternum"))}
    la, lb = per(a), per(b)
    for name in lb:
        print(f"| {v} | {name} | {la.get(name, float('nan')):.2f} | {lb[name]:.2f} |")
    if lb:
        vals = list(lb.values())
        print(f"| {v} | **mean ± std (max)** | {statistics.mean(la.values()):.2f} | "
              f"**{statistics.mean(vals):.2f} ± {statistics.pstdev(vals):.2f} ({max(vals):.2f})** |")

print("\n## Table 3: displacements over the fibroglandular tissue (mean ± std, mm)\n")
for v in volunteers:
    f = os.path.join(out, v, tag, "final")
    print(f"### {v}: estimated (T_m at θ*, T_r from the registration)\n")
    print(open(os.path.join(f, "table3.md")).read())
    print(f"### {v}: truth (T_m at θ_true on the truth mesh, T_r = the extra deformation)\n")
    print(open(os.path.join(f, "table3_true.md")).read())

print("## Registration verification and recovery (fibroglandular tissue)\n")
print("| volunteer | verification: T_r vs a known 4 mm ramp, RMSE (mm) | T_r(θ*) vs extra deformation, mean (mm) | "
      "T vs true motion, mean (mm) | T_m(θ*) vs T_m(θ_true), mean (mm) |")
print("|---|---|---|---|---|")
for v in volunteers:
    w = os.path.join(out, v)
    f = os.path.join(w, tag, "final")
    ver = field(load(os.path.join(w, tag, "verify.json")))
    rec = field(load(os.path.join(f, "extra_recovery.json")))
    tot = field(load(os.path.join(f, "total_error.json")))
    mod = field(load(os.path.join(f, "model_error.json")))
    print(f"| {v} | {ver.get('rmse_mm', float('nan')):.3f} | {rec.get('mean_mm', float('nan')):.3f} | "
          f"{tot.get('mean_mm', float('nan')):.3f} | {mod.get('mean_mm', float('nan')):.3f} |")

print("\n## Time per stage-2 evaluation (median over the successful evaluations, s; wall on the shared 2-core machine, CPU = user + system)\n")
print("| volunteer | FE solve | FE-warp | affine + FFD | CPU of the evaluation | model nodes | model tets |")
print("|---|---|---|---|---|---|---|")
for v in volunteers:
    m = os.path.join(out, v, tag)
    _, _, secs = fit_stats(m)
    q = load(os.path.join(m, "mesh_report.json"))["quality"]
    med = lambda k: statistics.median(s[k] for s in secs if k in s) if any(k in s for s in secs) else float("nan")
    print(f"| {v} | {med('fe_seconds'):.1f} | {med('warp_seconds'):.1f} | {med('registration_seconds'):.1f} | "
          f"{med('cpu_seconds'):.1f} | {q['nodes']} | {q['tets']} |")

print("\n## Figures\n")
for v in volunteers:
    for fig in ("fig_model_simulated", "fig_acquired", "fig_Tr_arrows", "fig_Tr_arrows_coronal",
                "fig_registration_simulated", "fig_difference_before", "fig_difference_after"):
        p = os.path.join(v, tag, "final", fig + ".png")
        if os.path.exists(os.path.join(out, p)):
            print(f"- {v}: [{fig}]({p})")
    p = os.path.join(v, tag, "final", "supine_skin_Tr.vtu")
    if os.path.exists(os.path.join(out, p)):
        print(f"- {v}: |T_r| on the supine skin (ParaView): {p}")
    print(f"- {v}: every evaluation: {v}/{tag}/fit/evaluations.md")
