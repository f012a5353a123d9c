"""Time one task-quality evaluation (paper Eq. 15-18) on the built-in cylinder power grasp.

Usage::

    python benchmarks/bench_quality.py [--repeats 300]

Prints the median wall time of :func:`graspmatch.quality.grasp_quality` under the gravity task (5
wrenches, i.e. 5 LPs) for a 12-contact subset of the example grasp (the issue's target:
<= 5 ms) and for all 20 contacts, plus Ferrari-Canny epsilon (target also <= 5 ms) on the same
grasps and on 40 seeded random whole-hand-like grasps (8-16 contacts on spheres and boxes).
Each epsilon line also gives the time with the previous nearest-facet search (the subset hull
rebuilt by Qhull every round) and the old/new ratio, measured alternately in the same run.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from graspmatch.example import example_grasp, random_contact_sets
from graspmatch.quality import epsilon as epsilon_module
from graspmatch.quality import ferrari_canny_epsilon, grasp_quality, gravity_task

#: The 12-contact grasp: three contacts per finger except the little finger, thumb pad and
#: proximal phalanx, one palm point.
TWELVE = (
    "index_distal_pad",
    "index_middle_palmar",
    "index_proximal_palmar_distal",
    "middle_distal_pad",
    "middle_middle_palmar",
    "ring_distal_pad",
    "ring_middle_palmar",
    "little_distal_pad",
    "little_middle_palmar",
    "thumb_distal_pad",
    "thumb_proximal_palmar",
    "palm_distal_middle",
)


def _median_ms(fn, repeats: int) -> float:  # type: ignore[no-untyped-def]
    fn()  # warm up (HiGHS instance, caches)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times)


def _epsilon_new_old_ms(grasps, repeats: int) -> tuple[float, float]:  # type: ignore[no-untyped-def]
    """Median over the grasps of each grasp's median :func:`ferrari_canny_epsilon` time [ms],
    with the current nearest-facet search and with the previous one, run alternately."""
    current = epsilon_module._nearest_facet_distance
    times: dict[str, list[list[float]]] = {"new": [[] for _ in grasps], "old": [[] for _ in grasps]}
    try:
        for _ in range(repeats + 1):  # the first pass warms up and is dropped
            for key, search in (("new", current), ("old", epsilon_module._rebuilt_nearest_facet_distance)):
                epsilon_module._nearest_facet_distance = search
                for i, (p, n, com, rho) in enumerate(grasps):
                    t0 = time.perf_counter()
                    ferrari_canny_epsilon(p, n, com, torque_scale_m=rho)
                    times[key][i].append(time.perf_counter() - t0)
    finally:
        epsilon_module._nearest_facet_distance = current
    new, old = (1e3 * statistics.median([statistics.median(t[1:]) for t in times[k]]) for k in ("new", "old"))
    return new, old


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=300)
    args = ap.parse_args()

    g = example_grasp()
    hand = g.hand_model()
    task = gravity_task(g.object.mass_kg)
    names = [c.name for c in g.contacts]
    for label, sel in (
        ("12 contacts", [names.index(n) for n in TWELVE]),
        ("20 contacts (whole example)", list(range(len(names)))),
    ):
        s = np.array(sel)

        def run(s: np.ndarray = s):  # type: ignore[no-untyped-def]
            return grasp_quality(
                hand,
                g.q,
                g.T,
                g.contact_ids[s],
                g.contact_normals[s],
                task,
                center_of_mass_object=np.zeros(3),
                contact_positions_object=g.contact_positions[s],
            )

        ms = _median_ms(run, args.repeats)
        r = run()
        print(
            f"quality, gravity task ({len(task.wrenches)} LPs), {label}: median {ms:.2f} ms "
            f"over {args.repeats} runs  (Q = {r.Q:.3f})"
        )
        grasp = (g.contact_positions[s], g.contact_normals[s], np.zeros(3), g.object.torque_scale_m)
        new, old = _epsilon_new_old_ms([grasp], max(20, args.repeats // 2))
        print(f"ferrari-canny epsilon, {label}: median {new:.2f} ms  (previous search {old:.2f} ms, {old / new:.1f}x)")
    new, old = _epsilon_new_old_ms(random_contact_sets(40, seed=40), max(5, args.repeats // 20))
    print(
        f"ferrari-canny epsilon, 40 random grasps of 8-16 contacts: median {new:.2f} ms  "
        f"(previous search {old:.2f} ms, {old / new:.1f}x)"
    )


if __name__ == "__main__":
    main()
