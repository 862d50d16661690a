"""``lpmav sim --log``: every simulated run in one MCAP file, in the flight recorder's layout.

Runs are laid end to end on one time line (a second apart), each with its run index, so that
Foxglove plays them one after another and ``lpmav replay`` (and ``--check``) reads them like a
flight. Each step is a ``control`` record with the controller's exact inputs (the fixes, and for
order 2 the simulated velocity before the step, ``run.v[k]``) and a ``state`` from the simulated
truth; each run ends with an ``outcome`` event. Fixes are not recorded separately: in simulation
they are exactly the controller's inputs.
"""
from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path

from .. import __version__
from ..gains import GainTable
from ..log.recorder import Recorder
from .closedloop import Run, SimOptions, World, simulate

log = logging.getLogger(__name__)
Progress = Callable[[int, int], None]

#: Simulated time between two runs on the log's time line.
RUN_GAP_S = 1.0


def run_options(options: SimOptions, index: int) -> SimOptions:
    """The options ``sim.simulate_many`` gives its run ``index`` (its own seed)."""
    return replace(options, seed=options.seed + index)


def simulate_many(table: GainTable, world: World, starts: Sequence[tuple[float, float]],
                  options: SimOptions | None = None, *,
                  progress: Progress | None = None) -> list[Run]:
    """``sim.simulate_many`` with ``record=True``: runs that keep their commands and fixes."""
    options = options or SimOptions()
    runs = []
    for i, s in enumerate(starts):
        runs.append(simulate(table, world, s, run_options(options, i), record=True))
        if progress is not None:
            progress(i + 1, len(starts))
    return runs


def record_sim(path: str | Path, table: GainTable, world: World, runs: Sequence[Run],
               options: SimOptions, argv: Sequence[str], *, progress: Progress | None = None,
               clock: Callable[[], int] = time.time_ns) -> dict[str, int]:
    """Write the runs of one ``lpmav sim`` to ``path``; returns the messages written per topic.

    Runs simulated without ``record=True`` are simulated again, one at a time, with the seed
    ``simulate_many`` gave them (the simulation is deterministic). Raises LogError if the file
    cannot be written.
    """
    start_ns = clock()
    config = options.controller_config()  # what simulate's Controller is built from
    rec = Recorder(path, table, controller=config, kind="sim", world_cells=world.cells,
                   world_goal=world.goal, start_ns=start_ns, clock=time.monotonic_ns,
                   metadata={"lpmav_version": __version__, "link": "sim", "autopilot": "sim",
                             "command_line": " ".join(argv), "world": world.name,
                             "runs": len(runs), "noise_m": options.noise_m,
                             "seed": options.seed, "t_max_s": options.t_max_s,
                             "lag_s": options.lag_s})
    t_ns = start_ns
    ok = 0
    try:
        for i, run in enumerate(runs):
            recorded = _recorded(table, world, run, options, i)
            t_ns = _write_run(rec, i, recorded, t_ns, table.params.altitude,
                              velocity_input=config.uses_velocity(table.order))
            ok += run.success
            t_ns += int(RUN_GAP_S * 1e9)
            if progress is not None:
                progress(i + 1, len(runs))
    except BaseException as e:
        rec.close(f"aborted: {type(e).__name__}", level="error")
        raise
    rec.close(f"{ok} of {len(runs)} runs succeeded", level="info" if ok == len(runs)
              else "warning")
    return rec.counts


def _recorded(table: GainTable, world: World, run: Run, options: SimOptions, index: int) -> Run:
    if run.commands or len(run.t) <= 1:
        return run
    again = simulate(table, world, run.start, run_options(options, index), record=True)
    if again.outcome != run.outcome or len(again.t) != len(run.t):
        log.warning("run %d re-simulated differently (%s, %d steps; was %s, %d steps); "
                    "recording the new one", index, again.outcome, len(again.t), run.outcome,
                    len(run.t))
    return again


def _write_run(rec: Recorder, index: int, run: Run, base_ns: int, altitude: float, *,
               velocity_input: bool) -> int:
    """One run's states and steps from ``base_ns``; returns the time of its last record."""
    yaw = 0.0
    t_ns = base_ns
    for k in range(len(run.t)):
        t_ns = base_ns + round(float(run.t[k]) * 1e9)
        ve, vn = float(run.v[k][0]), float(run.v[k][1])
        if math.hypot(ve, vn) > 1e-6:
            yaw = math.atan2(vn, ve)  # nose along the motion, for the Foxglove pose
        rec.state(t_ns, (float(run.p[k][0]), float(run.p[k][1]), altitude), (ve, vn, 0.0),
                  (0.0, 0.0, yaw), "sim", True, run=index)
        if k < len(run.commands):
            cmd = run.commands[k]
            rec.control(t_ns, run.fixes[k], (ve, vn) if velocity_input else None, cmd,
                        (cmd.velocity[1], cmd.velocity[0], 0.0), run=index)
    rec.event(t_ns, "outcome", run.outcome, "info" if run.success else "error", run=index)
    return t_ns
