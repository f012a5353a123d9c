"""Time one task-quality evaluation (paper Eq. 15-18) on the built-in cylinder power grasp.

Usage::

    python benchmarks/bench_quality.py [--repeats 300]

Prints the median wall time of :func:`graspmatch.quality.grasp_quality` under the gravity task (5
wrenches, i.e. 5 LPs) for a 12-contact subset of the example grasp (the issue's target:
<= 5 ms) and for all 20 contacts, plus Ferrari-Canny epsilon for comparison.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from graspmatch.example import example_grasp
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
        eps_ms = _median_ms(
            lambda s=s: ferrari_canny_epsilon(
                g.contact_positions[s],
                g.contact_normals[s],
                np.zeros(3),
                torque_scale_m=g.object.torque_scale_m,
            ),
            max(20, args.repeats // 10),
        )
        print(f"ferrari-canny epsilon, {label}: median {eps_ms:.2f} ms")


if __name__ == "__main__":
    main()
