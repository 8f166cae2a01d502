"""One main for every node, after ros2/examples: build, spin, and always clean up.

Building the node is the only place a bad parameter or a missing file can end it: such start-up
errors print a one-line reason and exit 2. Once the node spins, an exception escaping a
callback is a bug or bad input, never a bad parameter: it is logged with its traceback and the
node keeps serving (``rclpy.spin`` would instead end the process with it).
A node started by the graph runner (``OSF_STOP_WITH_PARENT`` = the runner's pid) stops cleanly,
as on Ctrl-C, when the runner is gone (killed without the chance to stop its graph), instead of
running on as an orphan.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import traceback
from collections.abc import Callable

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

STARTUP_EXIT_CODE = 2
PARENT_ENV = "OSF_STOP_WITH_PARENT"
PARENT_POLL_S = 0.5


def watch_parent(stop: threading.Event, log: Callable[[str], object]) -> None:
    """When ``$OSF_STOP_WITH_PARENT`` names this process's parent: set ``stop`` once that
    parent is gone (this process was re-parented)."""
    try:
        parent = int(os.environ.get(PARENT_ENV, ""))
    except ValueError:
        return
    if os.getppid() != parent:   # started by someone else, or the runner is already gone
        if not os.path.exists(f"/proc/{parent}"):
            stop.set()
        return

    def watch():
        while not stop.wait(PARENT_POLL_S):
            if os.getppid() != parent:
                log(f"the graph runner (pid {parent}) is gone: stopping")
                stop.set()
                return
    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


def spin_logging_errors(node: Node, executor: Executor,
                        stop: threading.Event | None = None) -> None:
    """Spin until shutdown (or ``stop``); a callback's exception is logged with its traceback,
    not raised."""
    while executor.context.ok() and not (stop is not None and stop.is_set()):
        try:
            executor.spin_once(timeout_sec=0.5)
        except ExternalShutdownException:
            raise
        except Exception:  # noqa: BLE001 (a callback's error of any kind must not end the node)
            node.get_logger().error("a callback raised; the node keeps serving:\n"
                                    + traceback.format_exc().rstrip())


def run_node(name: str, make_node: Callable[[], Node], args=None, *,
             startup_errors: tuple[type[BaseException], ...] = (ValueError,),
             executor: Callable[[], Executor] = SingleThreadedExecutor,
             park_on_interrupt: bool = False) -> None:
    """Run the node ``make_node()`` builds until Ctrl-C or shutdown.

    ``startup_errors``: what building the node may raise for bad input (rclpy's parameter
    errors are always among them). The node's ``on_shutdown()``, if it has one, runs before
    it is destroyed. With ``park_on_interrupt`` the context outlives Ctrl-C (so a robot can be
    parked): the first SIGINT only ends the spinning, between two waits, never as an exception
    inside rclpy (one raised mid-wait could leave the executor holding its lock, and parking
    then hung until the process was killed); a second SIGINT gives up on the clean stop."""
    options = SignalHandlerOptions.NO if park_on_interrupt else SignalHandlerOptions.ALL
    rclpy.init(args=args, signal_handler_options=options)
    stop = threading.Event()
    if park_on_interrupt:
        def on_sigint(signum, frame):
            if stop.is_set():
                raise KeyboardInterrupt
            stop.set()
        signal.signal(signal.SIGINT, on_sigint)
    node = None
    try:
        try:
            node = make_node()
        except (*startup_errors, ParameterException) as err:
            print(f"{name}: {err}", flush=True)
            raise SystemExit(STARTUP_EXIT_CODE) from None
        runner = executor()
        runner.add_node(node)
        watch_parent(stop, lambda text: node.get_logger().warning(text))
        spin_logging_errors(node, runner, stop)
        runner.remove_node(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            _shut_down(node)
        rclpy.try_shutdown()


def _shut_down(node: Node) -> None:
    on_shutdown = getattr(node, "on_shutdown", None)
    try:
        if on_shutdown is not None:
            on_shutdown()
    except KeyboardInterrupt:  # a second Ctrl-C: give up on the clean stop
        pass
    except Exception:  # noqa: BLE001
        print(f"{node.get_name()}: shutting down failed:\n{traceback.format_exc()}",
              file=sys.stderr, flush=True)
    finally:
        node.destroy_node()
