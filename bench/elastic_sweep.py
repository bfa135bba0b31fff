"""The elastic-joint figures of docs/elastic-joints.md §5–6: sto-ftsmc-ej on the shipped config with the
plant's stiffness / motor inertia at 0.5x and 2x the controller's (each alone and both at once), on rigid
joints, and its ablations.

    python bench/elastic_sweep.py [--jobs 2] [--duration 6] [--only robust|rigid|ablations]

Prints per run: MAE per joint of the true link error (deg), chatter J1-J3 and its max over all joints
(N·m RMS of Δτ), worst saturated fraction. Two worker processes by default (the machine has 2 cores).
"""

from __future__ import annotations

import argparse
from multiprocessing import Pool

UR5 = "ur5"
LAW = "sto-ftsmc-ej"
K0, JM0 = [2.5e4] * 3 + [5e3] * 3, [0.6] * 3 + [0.045] * 3
PLANTS = [("nominal", {}),
          ("K 0.5x", {"plant": {"joint_stiffness": [0.5 * k for k in K0]}}),
          ("K 2x", {"plant": {"joint_stiffness": [2.0 * k for k in K0]}}),
          ("Jm 0.5x", {"plant": {"motor_inertia": [0.5 * j for j in JM0]}}),
          ("Jm 2x", {"plant": {"motor_inertia": [2.0 * j for j in JM0]}})]
# both off at once: the four corners
PLANTS += [(f"K {a:g}x, Jm {b:g}x",
            {"plant": {"joint_stiffness": [a * k for k in K0], "motor_inertia": [b * j for j in JM0]}})
           for a in (0.5, 2.0) for b in (0.5, 2.0)]


def _g(**kw):
    return {"gains": {"tuned": {"elastic": kw}}}


ABLATIONS = [("lambda 0.9", _g(relaxation=0.9)), ("lambda 0.95", _g(relaxation=0.95)), ("Kf 0", _g(Kf=0.0)),
             ("tuned observer and surface", _g(L1=30.0, L2=440.0, L3=0.7, L4=200.0, C1=200.0, C2=2.0)),
             ("no Jm in M", {"robot": {"motor_inertia": None}}), ("link filter 1000 Hz", _g(link_filter_hz=1000.0)),
             ("link filter 100 Hz", _g(link_filter_hz=100.0)), ("Kf 2x", _g(Kf=[300.0] * 3 + [30.0, 30.0, 20.0]))]


def run(job):
    label, over, case, duration = job
    from stoftsmc_base.errors import RuntimeFault
    from stoftsmc_daemon.config import config_path, load_config_data, merge, parse_config
    from stoftsmc_daemon.control.metrics import tracking_metrics
    from stoftsmc_daemon.simulate import simulate

    path = config_path(UR5)
    cfg = parse_config(merge(load_config_data(path), over), str(path), base_dir=path.parent)
    try:
        res = simulate(cfg, case, law=LAW, duration=duration)
    except RuntimeFault as exc:
        return f"{label:28s} {case:3s} diverged: {exc}"
    m = tracking_metrics(res.q_ref - res.q_true, res.tau, res.saturated)
    mae = "/".join(f"{x:.4f}" for x in m["mae_deg"])
    chat = "/".join(f"{x:.2f}" for x in m["chatter_nm"][:3])
    sat = max(m["saturated_fraction"])
    return (f"{label:28s} {case:3s} MAE {mae} (max {max(m['mae_deg']):.4f}) chatter {chat} "
            f"(max {max(m['chatter_nm']):.2f}) sat {sat:.2%}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--duration", type=float, default=6.0)
    ap.add_argument("--only", choices=("robust", "rigid", "ablations"))
    a = ap.parse_args()
    jobs = []
    if a.only in (None, "robust"):
        jobs += [(lab, over, case, a.duration) for lab, over in PLANTS for case in ("I", "II", "III")]
    if a.only in (None, "rigid"):
        rigid = {"plant": {"elastic_joints": False}}
        jobs += [("rigid joints", rigid, case, a.duration) for case in ("I", "II", "III")]
    if a.only in (None, "ablations"):
        jobs += [(lab, over, "I", a.duration) for lab, over in ABLATIONS]
    with Pool(a.jobs) as pool:
        for line in pool.imap(run, jobs):
            print(line, flush=True)


if __name__ == "__main__":
    main()
