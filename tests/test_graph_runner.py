"""Graph files and the graph runner (our ``ros2 launch``): parsing, command lines, log files,
a dead required node stopping the graph with its name, respawn."""

import os
import signal
import subprocess
import time
from pathlib import Path

import pytest
import yaml

from osf_bringup.graph import GraphError, GraphFile, parse_overrides
from osf_bringup.launcher import GraphStopped, Launcher, executable
from osf_bringup.launcher import main as run_graph

from ros_harness import INSTALL, REPO, next_domain_id

GRAPHS = REPO / "src" / "osf_bringup" / "graphs"


def write_graph(tmp_path, nodes, name="graph.yaml"):
    path = tmp_path / name
    path.write_text(yaml.safe_dump({"nodes": nodes}))
    return path


def calibrator(**fields):
    """A light node to run: the calibrator starts without any file."""
    return {"package": "osf_perception", "executable": "calibrator", **fields}


def wait_for(predicate, timeout, what, launcher=None):
    deadline = time.monotonic() + timeout
    while not predicate():
        if launcher is not None:
            launcher.poll()
        if time.monotonic() > deadline:
            raise TimeoutError(f"timed out waiting for {what}")
        time.sleep(0.1)


def test_the_shipped_graph_files_load_and_name_installed_nodes():
    for path in sorted(GRAPHS.glob("*.yaml")):
        graph = GraphFile.load(path)
        for node in graph.nodes:
            exe = INSTALL / node.package / "lib" / node.package / node.executable
            assert exe.is_file(), f"{path.name}: {node.name} runs {exe}, which is not installed"
            for params in node.params_files:
                assert yaml.safe_load(open(params)), params
    names = {p.stem for p in GRAPHS.glob("*.yaml")}
    assert {"sim_perception", "sim_ground_truth", "sim_arm_perception", "real_rig"} <= names


def test_a_node_becomes_its_command_line(tmp_path):
    (tmp_path / "extra.yaml").write_text("/calibrator:\n  ros__parameters: {seed: 3}\n")
    path = write_graph(tmp_path, {"cal": calibrator(
        params_files=["extra.yaml", "package://osf_perception/config/calibrator.yaml"],
        parameters={"cameras": ["a", "b"], "threads": 1, "output_file": "package://"
                    "osf_sim_bridge/calib/sim_default.yaml"},
        remaps={"/osf/calibration": "/rig/calibration"})})
    graph = GraphFile.load(path, parse_overrides(["cal.seed:=7"]))
    args = graph.node("cal").arguments()
    assert args[:3] == ["--ros-args", "--params-file", str(tmp_path / "extra.yaml")]
    assert args[4].endswith("share/osf_perception/config/calibrator.yaml")
    assert "cameras:=[a, b]" in args and "threads:=1" in args and "seed:=7" in args
    output = [a for a in args if a.startswith("output_file:=")][0]
    assert output.endswith("share/osf_sim_bridge/calib/sim_default.yaml")
    assert args[-2:] == ["-r", "/osf/calibration:=/rig/calibration"]


@pytest.mark.parametrize("nodes, why", [
    ({}, "needs a 'nodes' mapping"),
    ({"a": {"package": "osf_perception"}}, "node 'a' needs a executable"),
    ({"a": calibrator(speed=3)}, "unknown fields \\['speed'\\]"),
    ({"a": calibrator(params_files=["missing.yaml"])}, "parameter file missing.yaml"),
    ({"a": calibrator(params_files=["package://no_such_package/x.yaml"])},
     "package 'no_such_package' is not installed"),
    ({"a": calibrator(respawn_delay=-1)}, "respawn_delay must be a number >= 0"),
])
def test_bad_graph_files_are_refused_with_the_reason(tmp_path, nodes, why):
    with pytest.raises(GraphError, match=why):
        GraphFile.load(write_graph(tmp_path, nodes))


def test_bad_overrides_are_refused(tmp_path):
    path = write_graph(tmp_path, {"a": calibrator()})
    with pytest.raises(GraphError, match="does not have: \\['b'\\]"):
        GraphFile.load(path, {"b": {"seed": 1}})
    with pytest.raises(GraphError, match="node.parameter:=value"):
        parse_overrides(["seed:=1"])
    with pytest.raises(GraphError, match="does not exist"):
        GraphFile.load(tmp_path / "nope.yaml")


def test_nodes_run_with_their_logs_and_a_dead_required_node_stops_the_graph(tmp_path):
    """A node that is not required may end and the graph goes on; the end of a required one
    (here killed, as a crash would) stops it. Each step waits on the logs, not on the clock:
    a node stopped while it still imports has written nothing."""
    path = write_graph(tmp_path, {
        "good": calibrator(),
        "bad": calibrator(parameters={"route": "teleport"}, required=False),  # exit 2 at start
    })
    logs = tmp_path / "logs"
    launcher = Launcher(GraphFile.load(path), logs,
                        env={"ROS_DOMAIN_ID": str(next_domain_id())}).start()
    try:
        wait_for(lambda: "no calibration published yet" in (logs / "good.log").read_text()
                 and launcher.dead() == ["bad"], 90, "the good node to spin, the bad to end",
                 launcher)
        assert launcher.poll() == []   # the bad node's end does not stop the graph
        os.kill(launcher.pid("good"), signal.SIGKILL)
        with pytest.raises(GraphStopped, match="required node good ended with exit code -9; "
                                                "its log: .*good.log"):
            wait_for(lambda: False, 30, "the good node's end", launcher)
    finally:
        codes = launcher.stop()
    assert codes == {"good": -9, "bad": 2}
    assert "route must be one of" in (logs / "bad.log").read_text()


def test_a_respawned_node_is_started_again(tmp_path):
    path = write_graph(tmp_path, {"flaky": calibrator(parameters={"route": "teleport"},
                                                      respawn=True, respawn_delay=0.2)})
    launcher = Launcher(GraphFile.load(path), tmp_path / "logs",
                        env={"ROS_DOMAIN_ID": str(next_domain_id())}).start()
    try:
        wait_for(lambda: launcher.running["flaky"].starts >= 3, 90, "two restarts", launcher)
    finally:
        launcher.stop()
    log = (tmp_path / "logs" / "flaky.log").read_text()
    assert "--- restart 1 ---" in log and "--- restart 2 ---" in log


def test_run_graph_says_which_node_died_and_exits_non_zero(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("ROS_DOMAIN_ID", str(next_domain_id()))
    path = write_graph(tmp_path, {"bad": calibrator(parameters={"route": "teleport"})})
    assert run_graph([str(path), "--logs", str(tmp_path / "logs"), "--quiet"]) == 1
    err = capsys.readouterr().err
    assert "required node bad ended with exit code 2" in err
    assert run_graph([str(tmp_path / "missing.yaml")]) == 2


def children_of(pid: int) -> list[int]:
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(stat.parent.name))
    return out


def alive(pid: int) -> bool:
    """Running, not a zombie (an orphan's new parent may never reap it here)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.parametrize("how", ["sigterm", "sigkill"])
def test_no_node_outlives_run_graph(tmp_path, how):
    """SIGTERM stops the graph as Ctrl-C does; after a SIGKILL, which the runner cannot
    handle, its nodes notice they were orphaned and stop on their own."""
    path = write_graph(tmp_path, {"cal": calibrator()})
    logs = tmp_path / "logs"
    proc = subprocess.Popen([executable("osf_bringup", "run_graph"), str(path),
                             "--logs", str(logs)], stdout=subprocess.PIPE, text=True,
                            env={**os.environ, "ROS_DOMAIN_ID": str(next_domain_id())})
    try:
        wait_for(lambda: (logs / "cal.log").is_file() and "no calibration published yet"
                 in (logs / "cal.log").read_text(), 60, "the node to spin")
        [node] = children_of(proc.pid)
        proc.send_signal(signal.SIGTERM if how == "sigterm" else signal.SIGKILL)
        wait_for(lambda: not alive(node), 20, "the node to stop")
        out = proc.communicate(timeout=20)[0]
    finally:
        if proc.poll() is None:
            proc.kill()
    if how == "sigterm":
        assert proc.returncode == 0 and "stopping the graph" in out
        assert "stopped (cal 0)" in out
        assert "[cal] [INFO]" in out and "no calibration published yet" in out  # the echo
    else:
        assert f"the graph runner (pid {proc.pid}) is gone: stopping" in \
            (logs / "cal.log").read_text()
