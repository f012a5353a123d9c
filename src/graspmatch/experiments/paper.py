"""The paper's own results (Li, Fu & Pollard 2007, Sec. VI), transcribed for comparison.

Every number here is quoted from the paper's text or Table II; nothing is computed.  Pose names
are our record names (``graspmatch.database.shapes.DATABASE_SHAPES``), in the paper's order 1..17.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TypedDict

#: Sec. VI-A groupings that "group together" in Fig. 18 (1-based paper numbers).
PAPER_GROUPS: tuple[tuple[int, ...], ...] = ((4, 5, 7), (8, 9), (15, 16))


@dataclass(frozen=True)
class PaperCandidate:
    """One row of Table II: a candidate pose, its valid alignments and clusters (None: "-")."""

    pose: str
    alignments: int
    clusters: int | None


#: Table II, keyed by (query object, partial?).  "Hand poses with 8 or fewer alignments were
#: not clustered" (clusters None).
PAPER_TABLE_II: dict[tuple[str, bool], tuple[PaperCandidate, ...]] = {
    ("mouthwash_bottle", False): (
        PaperCandidate("mug", 399, 4),
        PaperCandidate("phone", 15, 4),
        PaperCandidate("mouse", 2, None),
        PaperCandidate("coke_bottle", 380, 4),
        PaperCandidate("softball", 721, 2),
    ),
    ("mouthwash_bottle", True): (
        PaperCandidate("mouse", 0, None),
        PaperCandidate("jelly_jar", 218, 4),
        PaperCandidate("phone", 7, None),
        PaperCandidate("mug", 360, 4),
        PaperCandidate("coke_bottle", 11, 4),
    ),
    ("sander", False): (
        PaperCandidate("mug", 2, None),
        PaperCandidate("sauce_jar", 7, None),
        PaperCandidate("softball", 59, 2),
    ),
    ("sander", True): (
        PaperCandidate("softball", 31, 4),
        PaperCandidate("mug", 1, None),
        PaperCandidate("mouse", 0, None),
    ),
    ("spray_bottle", False): (
        PaperCandidate("phone", 4, None),
        PaperCandidate("mouse", 13, 4),
        PaperCandidate("jelly_jar", 163, 4),
    ),
    ("spray_bottle", True): (
        PaperCandidate("phone", 0, None),
        PaperCandidate("drill", 0, None),
        PaperCandidate("water_bottle", 243, 2),
        PaperCandidate("light_bulb", 13, 3),
    ),
}

#: Grasp candidates passed on to the quality metric per query (Fig. 22-24 captions: "the five
#: candidates", "the twelve candidates", ...): clusters, or every alignment when not clustered.
PAPER_CANDIDATES: dict[tuple[str, bool], int] = {
    ("mouthwash_bottle", False): 16,
    ("mouthwash_bottle", True): 19,
    ("sander", False): 11,
    ("sander", True): 5,
    ("spray_bottle", False): 12,
    ("spray_bottle", True): 5,
}

#: Fig. 21: the pose whose clusters the paper shows for each of its four queries, and how many.
PAPER_FIG21: tuple[tuple[str, bool, str, int], ...] = (
    ("mouthwash_bottle", False, "coke_bottle", 4),
    ("spray_bottle", False, "jelly_jar", 4),
    ("sander", True, "softball", 4),
    ("spray_bottle", True, "light_bulb", 3),
)

#: Sec. VI-D: average Q of the candidates of each pose, mouthwash bottle (whole object).
PAPER_MOUTHWASH_MEAN_Q: dict[str, float] = {
    "mug": 0.602,
    "phone": 6.01,
    "mouse": 1.34,
    "coke_bottle": 8.065,
    "softball": 5.537,
}

#: Fig. 22-24: the pose of the best grasp the paper shows per query object and condition.
PAPER_BEST_POSE: dict[tuple[str, bool], tuple[str, ...]] = {
    ("spray_bottle", True): ("light_bulb",),
    ("spray_bottle", False): ("jelly_jar", "jelly_jar", "phone"),
    ("mouthwash_bottle", True): ("phone",),
    ("mouthwash_bottle", False): ("coke_bottle", "softball"),
    ("sander", True): ("softball", "softball"),
    ("sander", False): ("sauce_jar",),
}

#: Fig. 26: two softball candidates for the mouthwash bottle (whole): index, ring and little
#: finger contacts only -> Q = 0; with an extra thumb contact -> Q = 12.56.
PAPER_FIG26 = {"one_side_Q": 0.0, "with_thumb_Q": 12.56}


class PaperFig27(TypedDict):
    """Fig. 27 quality values: phone grasp without a thumb contact, palm up, the two palm-down grasps."""

    no_thumb_Q: float
    palm_up_Q: float
    palm_down_Q: tuple[float, float]


#: Fig. 27: phone candidates for the spray bottle (whole): no thumb contact 1.55; palm up 24.3;
#: palm down 13.2 and 13.58 (similar contacts, different orientation).
PAPER_FIG27: PaperFig27 = {"no_thumb_Q": 1.55, "palm_up_Q": 24.3, "palm_down_Q": (13.2, 13.58)}

#: Sec. VII: "processing a new object to obtain a small set of grasps to present to the user
#: requires several minutes of running time" (2007 hardware).
PAPER_SECONDS_PER_QUERY = "several minutes"
