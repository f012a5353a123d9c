"""Benchmark: cost of the thin-wall-safe penetration tests (graspmatch.thinwall, issue 13).

For each built-in record, its hand posture on its own object under ``--candidates`` wrist poses
(the record's, shifted by up to 1 cm): the pruning's piercing test (:class:`PierceCheck`, one
vectorised call; also with ``thin_only``, fast mode's form) against the 38-point signed-distance
check it follows, per candidate; then the refinement of the record's grasp without and with the
link spheres (``link_collision``; sphere depth ``r - d(centre)`` and fast mode's far-point test,
``Params.link_sphere_depth``), per grasp.  Times are wall times on a machine shared with other
work (an upper figure).

    python benchmarks/bench_thinwall.py [--candidates 200] [--records mug,drill,...]
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--candidates", type=int, default=200)
    ap.add_argument("--records", default="", help="comma-separated record names (default: all)")
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    from graspmatch.database.store import load_database
    from graspmatch.hand.model import HandModel
    from graspmatch.params import Params
    from graspmatch.refine import refine_grasp
    from graspmatch.thinwall import PierceCheck

    db = load_database(None)
    hand = HandModel()
    names = [n for n in args.records.split(",") if n] or db.names
    rng = np.random.default_rng(0)
    tot = {"points": 0.0, "pierce": 0.0, "thin": 0.0, "ref0": 0.0, "ref1": 0.0, "ref2": 0.0}
    n_c = 0
    print(
        "| record | 38 points ms/cand | pierce ms/cand | pierced | thin-only ms/cand | pierced | refine ms | "
        "+links ms | +links far ms | pen mm | +links mm | +links far mm |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for name in names:
        rec = db.record(name)
        obj = db.object(rec)
        sd = obj.signed_distance
        Ts = np.repeat(rec.T[None], args.candidates, axis=0)
        Ts[:, :3, 3] += rng.uniform(-0.01, 0.01, (args.candidates, 3))
        H38 = hand.contact_positions(rec.q)
        check = PierceCheck(hand, rec.q)
        sd(np.zeros((1, 3)))  # build the tree
        t = time.perf_counter()
        P = np.einsum("nij,kj->nki", Ts[:, :3, :3], H38) + Ts[:, None, :3, 3]
        sd(P.reshape(-1, 3))
        t_pts = time.perf_counter() - t
        t = time.perf_counter()
        hit = check(Ts, lambda X, sd=sd: sd(X).distance)
        t_pc = time.perf_counter() - t
        t = time.perf_counter()
        hit_t = check(Ts, lambda X, sd=sd: sd(X).distance, lambda X, sd=sd: sd(X).closest)
        t_th = time.perf_counter() - t
        t = time.perf_counter()
        r0 = refine_grasp(hand, rec.q, rec.T, rec.contact_ids, obj.distance_arrays, optimise_wrist=True)
        t_r0 = time.perf_counter() - t
        t = time.perf_counter()
        r1 = refine_grasp(
            hand, rec.q, rec.T, rec.contact_ids, obj.distance_arrays, optimise_wrist=True, link_collision=True,
            params=Params(link_sphere_depth="centre"),
        )  # fmt: skip
        t_r1 = time.perf_counter() - t
        t = time.perf_counter()
        r2 = refine_grasp(
            hand, rec.q, rec.T, rec.contact_ids, obj.distance_arrays, optimise_wrist=True, link_collision=True,
            params=Params(link_sphere_depth="far"),
        )  # fmt: skip
        t_r2 = time.perf_counter() - t
        n = args.candidates
        print(
            f"| {name} | {1e3 * t_pts / n:.3f} | {1e3 * t_pc / n:.3f} | {int(hit.sum())}/{n} | {1e3 * t_th / n:.3f} | "
            f"{int(hit_t.sum())}/{n} | {1e3 * t_r0:.0f} | {1e3 * t_r1:.0f} | {1e3 * t_r2:.0f} | "
            f"{1e3 * r0.max_penetration_m:.2f} | {1e3 * r1.max_penetration_m:.2f} | {1e3 * r2.max_penetration_m:.2f} |"
        )
        tot["points"] += t_pts
        tot["pierce"] += t_pc
        tot["thin"] += t_th
        tot["ref0"] += t_r0
        tot["ref1"] += t_r1
        tot["ref2"] += t_r2
        n_c += n
    k = len(names)
    print(
        f"\nmean: 38-point check {1e3 * tot['points'] / n_c:.3f} ms per candidate, piercing test "
        f"{1e3 * tot['pierce'] / n_c:.3f} ms per candidate ({1e3 * tot['thin'] / n_c:.3f} thin parts only); "
        f"refinement {1e3 * tot['ref0'] / k:.0f} ms, with the link spheres {1e3 * tot['ref1'] / k:.0f} ms "
        f"(r - d) and {1e3 * tot['ref2'] / k:.0f} ms (far point) per grasp"
    )


if __name__ == "__main__":
    main()
