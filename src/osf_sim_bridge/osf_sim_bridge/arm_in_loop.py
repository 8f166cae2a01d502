"""The arm in the loop without ROS or hardware: the simulated ViperX 300 behind its
joint_trajectory_controller, in simulated time, and a driver run against it as the nodes run.

Kept apart from ``sim_arm`` (the arm's bodies, which ``world`` builds) because it builds a world
itself: the two in one module would import each other.
"""

from __future__ import annotations

import numpy as np

from osf_sim_bridge.world import ArmMount, World, WorldConfig
from osf_viperx.joint_trajectory import JointPath
from osf_viperx.vx300s import SLEEP_POSE, PusherTool


class SimulatedArm:
    """The arm alone (no table, no objects) in its own world, behind its controller, in
    simulated time: ``send`` a path, ``step`` the clock, read joint states and the tip."""

    def __init__(self, table_from_base: np.ndarray, tool: PusherTool | None = None,
                 q0=SLEEP_POSE, time_step: float = 1.0 / 240.0):
        mount = ArmMount(np.asarray(table_from_base, dtype=float), tool or PusherTool(),
                         tuple(np.asarray(q0, dtype=float)))
        self.world = World(WorldConfig(time_step=time_step, settle_steps=0), with_table=False,
                           arm=mount)
        self.world.reset([], np.zeros((0, 7)))
        self._attach()

    @classmethod
    def in_world(cls, world) -> SimulatedArm:
        """The arm of a world that has one (and has been reset), with its table and objects."""
        if world.arm is None:
            raise ValueError("the world has no arm, or has not been reset")
        out = cls.__new__(cls)
        out.world = world
        out._attach()
        return out

    def _attach(self) -> None:
        self.arm = self.world.arm
        self.controller = self.world.arm_controller
        self.time_step = self.world.config.time_step
        # On the wire between the driver and the arm: kept across run_in_loop calls, so a
        # state measured before a command is sent still reaches the driver after it.
        self.paths_in_flight: list[tuple[float, JointPath]] = []   # (arrives at, path)
        self.states_in_flight: list[tuple[float, np.ndarray]] = []  # (measured at, positions)

    @property
    def time(self) -> float:
        return self.world.time

    def close(self) -> None:
        self.world.close()

    def __enter__(self) -> SimulatedArm:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def send(self, path: JointPath | None, lead: float = 0.02) -> None:
        """What the driver publishes, as the controller receives it now (None: the driver had
        nothing to send)."""
        if path is not None:
            self.world.send_arm_path(path, lead)

    def step(self) -> None:
        self.world.physics_step(np.zeros(2))

    def joint_state(self) -> tuple[np.ndarray, np.ndarray]:
        return self.arm.joint_state()

    def tip(self) -> np.ndarray:
        return self.arm.tip()


def run_in_loop(sim: SimulatedArm, driver, seconds: float, state_rate: float = 100.0,
                control_rate: float = 50.0, latency: float = 0.0,
                state_delay: float = 0.0) -> np.ndarray:
    """Run ``driver`` (a PusherDriver) against ``sim`` for ``seconds`` of simulated time, the
    way the nodes run: joint states at ``state_rate``, reaching the driver ``state_delay``
    seconds after they were measured (stamped, as a busy core delays them), the driver's tick
    at ``control_rate``, every path sent arriving ``latency`` seconds later. Returns (steps, 4)
    rows of time and the simulated tip (PyBullet's kinematics, not the driver's)."""
    steps = int(round(seconds / sim.time_step))
    state_every = max(1, int(round(1.0 / (state_rate * sim.time_step))))
    tick_every = max(1, int(round(1.0 / (control_rate * sim.time_step))))
    in_flight, states = sim.paths_in_flight, sim.states_in_flight
    rows = np.zeros((steps, 4))

    def send(path):
        if path is not None:
            in_flight.append((sim.time + latency, path))

    for i in range(steps):
        if i % state_every == 0:
            states.append((sim.time, sim.joint_state()[0]))
        while states and states[0][0] + state_delay <= sim.time + 1e-12:
            measured_at, q = states.pop(0)
            send(driver.joint_state(q, sim.time, sim.time - measured_at))
        if i % tick_every == 0:
            send(driver.tick(sim.time))
        while in_flight and in_flight[0][0] <= sim.time + 1e-12:
            sim.send(in_flight.pop(0)[1])
        sim.step()
        rows[i, 0], rows[i, 1:] = sim.time, sim.tip()
    return rows
