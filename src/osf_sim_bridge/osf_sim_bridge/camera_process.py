"""The rig's cameras rendered in a process of their own, from snapshots of the world.

A continuous world runs in real time: its physics and the arm's controller must tick at their
rate whatever the cameras cost, as a real arm's controller does not wait for the webcams (three
640x480 renders on one core took long enough that the simulated arm fell behind its
trajectory and the driver halted it; ``benchmarks/sim.py`` measures the control rate while
rendering). The world takes a ``Snapshot`` (every body's pose and the arm's joints, a copy of
microseconds), hands it here, and keeps stepping; a mirror world in the child process places
its bodies as the snapshot says and renders every camera. Each frame is that of the instant its
snapshot was taken, as a camera's frame is that of its exposure.

The child is started with ``spawn``: a fork of a process whose DDS threads already run can hang.
"""

from __future__ import annotations

import multiprocessing as mp
import traceback

import numpy as np

from osf_sim_bridge.camera import Light, Render, SimCamera
from osf_sim_bridge.world import ArmMount, Snapshot, World, WorldConfig


class CameraProcessError(RuntimeError):
    """The camera process failed or died; the text says why."""


def _serve(conn, cameras, config, light, ycb_root, arm) -> None:
    world = World(config, ycb_root, arm=arm)
    try:
        while True:
            kind, payload = conn.recv()
            if kind == "stop":
                return
            try:
                if kind == "scene":
                    names, poses, pusher_xy = payload
                    world.reset(names, poses, pusher_xy, settle_steps=0)
                    conn.send(("ok", None))
                elif kind == "render":
                    world.show(payload)
                    # No depth: the bridge publishes none, and it would double the bytes.
                    renders = [world.render(cam, light) for cam in cameras]
                    conn.send(("frames", [(r.rgb, r.labels) for r in renders]))
                else:
                    conn.send(("error", f"unknown request {kind!r}"))
            except Exception:  # noqa: BLE001 (the parent logs it; the process keeps serving)
                conn.send(("error", traceback.format_exc()))
    except (EOFError, KeyboardInterrupt):
        return
    finally:
        world.close()


class CameraProcess:
    """Renders ``cameras`` of a world like ``World(config, ycb_root, arm=arm)`` in a child
    process. ``load`` a scene (after every reset), then ``request`` a snapshot's frames and
    ``frames`` to collect them; one request at a time, as one camera exposes one frame."""

    def __init__(self, cameras: list[SimCamera], config: WorldConfig, light: Light,
                 ycb_root: str | None = None, arm: ArmMount | None = None):
        self.cameras = list(cameras)
        ctx = mp.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self._process = ctx.Process(target=_serve, name="osf-sim-cameras", daemon=True,
                                    args=(child, self.cameras, config, light, ycb_root, arm))
        self._process.start()
        child.close()
        self.busy = False
        self._discard = False    # the frame in flight shows a scene since replaced

    def _send(self, message) -> None:
        try:
            self._conn.send(message)
        except OSError as err:   # a broken pipe: the child is gone
            raise CameraProcessError(f"the camera process is gone (exit code "
                                     f"{self._process.exitcode}): {err}") from None

    def _reply(self, timeout: float | None):
        if not self._conn.poll(timeout):
            if not self._process.is_alive():
                raise CameraProcessError(f"the camera process died (exit code "
                                         f"{self._process.exitcode})")
            return None
        try:
            kind, payload = self._conn.recv()
        except (EOFError, OSError) as err:
            raise CameraProcessError(f"the camera process closed its pipe ({err!r})") from None
        if kind == "error":
            raise CameraProcessError(f"the camera process failed:\n{payload}")
        return kind, payload

    def load(self, names: list[str], poses: np.ndarray, pusher_xy) -> None:
        """The episode's objects (and pusher), as the world was just reset with them. Not
        waited for (the world's clock runs on meanwhile): a frame of the old scene still in
        flight is dropped, and the next request renders the new scene."""
        self._send(("scene", (list(names), np.asarray(poses, dtype=float),
                              None if pusher_xy is None else np.asarray(pusher_xy))))
        self._discard = self.busy

    def request(self, snapshot: Snapshot) -> None:
        if self.busy:
            raise CameraProcessError("a frame is still being rendered")
        self._send(("render", snapshot))
        self.busy = True

    def frames(self, timeout: float | None = 0.0) -> list[tuple[SimCamera, Render]] | None:
        """The requested frames once rendered (waiting up to ``timeout`` s; None: for ever),
        else None."""
        if not self.busy:
            return None
        while True:
            reply = self._reply(timeout)
            if reply is None:
                return None
            if reply[0] == "ok":      # a scene loaded; the frame comes after it
                continue
            self.busy = False
            if self._discard:
                self._discard = False
                return None
            return [(cam, Render(rgb, labels, None))
                    for cam, (rgb, labels) in zip(self.cameras, reply[1], strict=True)]

    def close(self) -> None:
        if self._process.is_alive():
            try:
                self._conn.send(("stop", None))
            except (BrokenPipeError, OSError):
                pass
            self._process.join(timeout=5.0)
            if self._process.is_alive():
                self._process.kill()
        self._conn.close()

    def __enter__(self) -> CameraProcess:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
