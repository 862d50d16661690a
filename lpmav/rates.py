"""The per-cell LP's rates and objective: one type for the mission, the gain table and the planner.

A value module that imports nothing from lpmav, below ``mission``, so that the onboard path (which
reads gain tables) need not load the mission reader.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

#: lp.md: progress mode keeps at least this share of each cell's best progress by default.
DEFAULT_PROGRESS_SHARE = 0.5


@dataclass(frozen=True, slots=True)
class Rates:
    """The per-cell LP's rates and the objective they are weighed in (lp.md): the mission's
    ``controller`` section, and the same fields of a gain table's ``params`` (gains.md) and of the
    planner's ``LpParams``, which hold one of these.

    ``c_b``/``c_v`` have one entry per order (1/s); ``c_dyn`` 1/s. ``objective`` is "progress" or
    "weighted"; ``w_b``/``w_l`` are the weighted objective's weights (None in progress mode),
    ``progress_share`` the progress objective's share (None in weighted mode).
    """

    c_b: tuple[float, ...]
    c_v: tuple[float, ...]
    c_dyn: float
    w_b: float | None
    w_l: float | None
    objective: str = "weighted"
    progress_share: float | None = None

    def as_progress(self) -> Rates:
        """The same rates with the progress objective (a weighted mission's share is the
        default one: it cannot set another).

        >>> Rates((0.5,), (0.1,), 1.0, 1.0, 5.0).as_progress().progress_share
        0.5
        """
        share = DEFAULT_PROGRESS_SHARE if self.progress_share is None else self.progress_share
        return replace(self, objective="progress", progress_share=share)
