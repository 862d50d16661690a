"""Laps of a patrol cycle, counted from cell transitions: the one lap rule of fly and sim."""
from __future__ import annotations


class LapCounter:
    """Counts laps of the patrol cycle from the controller's cell transitions: a step to the
    cycle's next cell counts one; a lap is ``len(cycle)`` of them (other steps count nothing).

    >>> lap = LapCounter((0, 1, 2))
    >>> [lap.update(c) for c in (0, 1, 1, 2, 0, None, 1)], lap.laps
    ([False, False, False, False, True, False, False], 1)
    """

    def __init__(self, cycle: tuple[int, ...]) -> None:
        self.next = {c: cycle[(k + 1) % len(cycle)] for k, c in enumerate(cycle)}
        self.n = len(cycle)
        self.steps = 0
        self.last: int | None = None

    @property
    def laps(self) -> int:
        return self.steps // self.n if self.n else 0

    def update(self, cell: int | None) -> bool:
        """The cell now (None: unknown, ignored); True when this step completes a lap."""
        if cell is None or cell == self.last:
            return False
        counted = self.last is not None and self.next.get(self.last) == cell
        self.steps += counted
        self.last = cell
        return counted and self.steps % self.n == 0
