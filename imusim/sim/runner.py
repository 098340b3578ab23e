"""The simulation of any scenario: one door for the two simulators.

It lives apart from :mod:`imusim.sim.replay` and :mod:`imusim.sim.simulate` because it needs
both of them, and :mod:`imusim.sim.simulate` (through the flight plan) needs the scenario module,
which reads the replay settings: a dispatcher inside ``replay`` would close that circle.
"""

from __future__ import annotations

from imusim.sim.replay import ReplaySimulation
from imusim.sim.simulate import Simulation


def simulation_for(scenario, **kwargs):
    """The run of any scenario: :class:`~imusim.sim.replay.ReplaySimulation` for
    ``kind = "replay"``, else :class:`~imusim.sim.simulate.Simulation` (same keyword arguments;
    ``prefetch`` is the flight simulator's only)."""
    if scenario.kind == "replay":
        kwargs.pop("prefetch", None)
        return ReplaySimulation(scenario, **kwargs)
    return Simulation(scenario, **kwargs)


__all__ = ["simulation_for"]
