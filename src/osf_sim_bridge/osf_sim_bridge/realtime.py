"""Keeping a simulated world's clock with the wall clock, one control tick at a time."""

from __future__ import annotations


class RealTimeSteps:
    """Physics steps owed to the wall clock. The part of a step left over at one tick is carried
    to the next: rounded per tick, a 100 Hz tick at 240 Hz physics ran 2 of its 2.4 steps and
    the world fell behind real time by a sixth (the simulated arm then lagged its driver's plan
    until the driver halted it). Time past ``max_steps`` in one tick is dropped, not owed: a
    stall is not made up by running the world fast."""

    def __init__(self, time_step: float, max_steps: int):
        if time_step <= 0 or max_steps < 1:
            raise ValueError(f"need time_step > 0 and max_steps >= 1, got {time_step}, "
                             f"{max_steps}")
        self.time_step, self.max_steps = float(time_step), int(max_steps)
        self._owed = 0.0   # s of real time not yet simulated, under one step once paid

    def restart(self) -> None:
        """Time before now is not owed (a set-up, a paused lock-step world)."""
        self._owed = 0.0

    def advance(self, elapsed: float) -> tuple[int, float]:
        """``(steps, dropped_s)`` for ``elapsed`` s of real time since the last call."""
        self._owed += max(float(elapsed), 0.0)
        wanted = int(self._owed / self.time_step + 1e-9)
        steps = min(wanted, self.max_steps)
        dropped = (wanted - steps) * self.time_step
        self._owed -= wanted * self.time_step
        return steps, dropped
