"""The node runner every node's main() uses: start-up errors exit 2 with a reason, a callback's
exception is logged with its traceback and the node keeps serving; parameters declared from a
settings dataclass take its defaults."""

from dataclasses import dataclass
from pathlib import Path

import pytest
import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import String

from osf_common.nodes.parameters import declare_settings
from osf_common.nodes.runner import STARTUP_EXIT_CODE

from ros_harness import NodeProcess, python_script, spin_until

FAULTY = Path(__file__).parent / "faulty_node.py"


def test_a_callback_exception_is_logged_with_its_traceback_and_the_node_keeps_serving(
        ros_context):
    context, domain_id = ros_context
    node = Node("faulty_test", context=context)
    got = []
    node.create_subscription(String, "/faulty/out", lambda m: got.append(m.data), 10)
    pub = node.create_publisher(String, "/faulty/in", 10)
    with NodeProcess(python_script(FAULTY), domain_id) as proc:
        # Discovery first: the first message that comes back proves the node hears us.
        spin_until(node, lambda: (pub.publish(String(data="hello")), bool(got))[1], 60,
                   "the faulty node's first echo")
        pub.publish(String(data="boom"))
        got.clear()
        spin_until(node, lambda: (pub.publish(String(data="after")), "after" in got)[1], 30,
                   "an echo after the failing callback")
        assert proc.proc.poll() is None, "the node ended on a callback's exception"
        code = proc.stop(timeout=30)
        out = proc.output()
    node.destroy_node()
    assert code != STARTUP_EXIT_CODE and code == 0, out
    assert "Traceback (most recent call last)" in out, out
    assert "RuntimeError: boom inside the callback" in out, out
    assert "keeps serving" in out


def test_a_start_up_error_exits_2_with_its_reason(ros_context):
    _, domain_id = ros_context
    with NodeProcess(python_script(FAULTY, "--bad-start"), domain_id) as proc:
        code = proc.proc.wait(60)
        out = proc.output()
    assert code == STARTUP_EXIT_CODE, out
    assert "faulty: bad parameter on purpose" in out
    assert "Traceback" not in out


@dataclass(frozen=True)
class Settings:
    rate: float = 5.0
    names: tuple[str, ...] = ("a", "b")
    size: int | None = None
    mode: str = "fast"

    def __post_init__(self):
        if self.mode not in ("fast", "slow"):
            raise ValueError(f"mode must be fast or slow, got {self.mode!r}")


DESCRIPTIONS = {"rate": "Hz", "names": "which", "size": ("px; 0 = as seen", 0), "mode": "how"}


def test_settings_take_the_dataclass_defaults_and_the_overrides(ros_context):
    context, _ = ros_context
    plain = Node("plain", context=context)
    assert declare_settings(plain, Settings(), DESCRIPTIONS) == Settings()
    described = plain.describe_parameter("rate")
    assert described.description == "Hz"
    over = Node("over", context=context, parameter_overrides=[
        Parameter("x.rate", value=2.5), Parameter("x.names", value=["c"]),
        Parameter("x.size", value=64)])
    s = declare_settings(over, Settings(), DESCRIPTIONS, prefix="x.")
    assert s == Settings(rate=2.5, names=("c",), size=64)
    bad = Node("bad", context=context, parameter_overrides=[Parameter("mode", value="warp")])
    with pytest.raises(ValueError, match="mode must be fast or slow"):
        declare_settings(bad, Settings(), DESCRIPTIONS)
    for n in (plain, over, bad):
        n.destroy_node()


def test_a_none_default_needs_a_stand_in(ros_context):
    context, _ = ros_context
    node = Node("stand_in", context=context)
    with pytest.raises(TypeError, match="stand-in"):
        declare_settings(node, Settings(), {"size": "px"})
    node.destroy_node()
    assert rclpy.ok(context=context)
