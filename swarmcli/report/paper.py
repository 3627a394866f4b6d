"""The values the paper reports (Jarvis et al., Nanomaterials 2024), for comparisons and plots.

Success rates are the operator's, in % of the chains through the goal outlet, over 10 trials
(tree5-like network, 500 chains, B = 3 mT). The paper's Fig. 8 text prints the flow as
"0.02 mm/s", read here as 0.02 m/s (issue 7).
"""

from __future__ import annotations

from typing import NamedTuple


class PaperPoint(NamedTuple):
    figure: str  # "fig7" (success against flow) or "fig8" (against the gradient limit)
    start: str  # clump or split
    flow_m_per_s: float
    gradient_limit_mT_per_m: float
    success_percent: float
    sd_percent: float | None  # None where the paper gives no standard deviation


PAPER_POINTS: tuple[PaperPoint, ...] = (
    PaperPoint("fig7", "clump", 0.005, 500, 99.7, 0.8),
    PaperPoint("fig7", "clump", 0.01, 500, 95.2, 6.8),
    PaperPoint("fig7", "clump", 0.055, 500, 27.0, None),
    PaperPoint("fig7", "clump", 0.06, 500, 35.2, 12.7),
    PaperPoint("fig7", "split", 0.06, 500, 58.9, None),
    PaperPoint("fig8", "clump", 0.02, 1000, 100.0, 0.0),
    PaperPoint("fig8", "clump", 0.02, 900, 100.0, 0.0),
    PaperPoint("fig8", "clump", 0.02, 800, 100.0, 0.0),
    PaperPoint("fig8", "clump", 0.02, 700, 99.2, None),
    PaperPoint("fig8", "clump", 0.02, 600, 97.7, None),
    PaperPoint("fig8", "clump", 0.02, 100, 30.8, 0.7),
)
# Fig. 7: the split start does better than the clump beyond this flow speed (m/s)
SPLIT_ABOVE_CLUMP_BEYOND_M_PER_S = 0.025

# Fig. 6: mean deviation of the simulated from the measured time to travel 1 mm, %
FIG6_MEAN_DEVIATION_PERCENT = {"2 mT": 10.4, "3 mT": 5.9, "all": 8.0}


def paper_points(figure: str) -> tuple[PaperPoint, ...]:
    return tuple(p for p in PAPER_POINTS if p.figure == figure)
