"""Graph files: which nodes a rig runs, with which parameters and remaps (our stand-in for a
``ros2 launch`` file, since launch is not on PyPI).

A graph file is YAML::

    nodes:
      bridge:                                   # the node's name in logs
        package: osf_sim_bridge
        executable: pybullet_bridge
        params_files:                           # in order; later files win
          - package://osf_sim_bridge/config/pybullet_bridge.yaml
        parameters: {render_width: 64}          # overrides, after the files
        remaps: {/sim/ground_truth: /osf/scene}
        respawn: false                          # restart it when it ends
        respawn_delay: 1.0                      # s
        required: true                          # its end stops the graph (unless respawned)
    env: {SOME_VARIABLE: value}                 # optional, for every node

A relative ``params_files`` path is taken from the graph file's folder; ``package://P/...``
(there, or as a string parameter's value) from package P's installed share folder.
``NodeSpec.arguments`` turns a node into its command line's --ros-args.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import yaml

from osf_common.share import installed_file


class GraphError(ValueError):
    """A graph file that cannot be run; the text names the file, the node and the field."""


@dataclass(frozen=True)
class NodeSpec:
    name: str
    package: str
    executable: str
    params_files: tuple[str, ...] = ()
    parameters: dict = field(default_factory=dict)
    remaps: dict = field(default_factory=dict)
    respawn: bool = False
    respawn_delay: float = 1.0
    required: bool = True

    def arguments(self) -> list[str]:
        """The node's --ros-args: parameter files, then parameters, then remaps."""
        args = []
        for path in self.params_files:
            args += ["--params-file", path]
        for key, value in self.parameters.items():
            args += ["-p", f"{key}:={parameter_text(value)}"]
        for source, target in self.remaps.items():
            args += ["-r", f"{source}:={target}"]
        return ["--ros-args", *args] if args else []


def parameter_text(value) -> str:
    """A parameter value as ROS parses it on the command line (YAML)."""
    return yaml.safe_dump(value, default_flow_style=True, width=10_000).strip().removesuffix(
        "\n...").strip()


NODE_KEYS = {"package", "executable", "params_files", "parameters", "remaps", "respawn",
             "respawn_delay", "required"}


@dataclass(frozen=True)
class GraphFile:
    path: Path
    nodes: tuple[NodeSpec, ...]
    env: dict

    @classmethod
    def load(cls, path: str | Path, overrides: dict[str, dict] | None = None) -> GraphFile:
        """Read ``path``; ``overrides`` {node: {parameter: value}} go after its parameters."""
        path = Path(path)
        if not path.is_file():
            raise GraphError(f"graph file {path} does not exist")
        try:
            doc = yaml.safe_load(path.read_text())
        except yaml.YAMLError as err:
            raise GraphError(f"{path} is not valid YAML: {err}") from None
        if not isinstance(doc, dict) or not isinstance(doc.get("nodes"), dict) \
                or not doc["nodes"]:
            raise GraphError(f"{path}: needs a 'nodes' mapping of at least one node")
        overrides = overrides or {}
        unknown = sorted(set(overrides) - set(doc["nodes"]))
        if unknown:
            raise GraphError(f"{path}: overrides name nodes it does not have: {unknown}")
        nodes = tuple(_node(path, name, entry, overrides.get(name, {}))
                      for name, entry in doc["nodes"].items())
        env = doc.get("env") or {}
        if not isinstance(env, dict):
            raise GraphError(f"{path}: 'env' must be a mapping")
        return cls(path, nodes, {str(k): str(v) for k, v in env.items()})

    def node(self, name: str) -> NodeSpec:
        for spec in self.nodes:
            if spec.name == name:
                return spec
        raise KeyError(name)


def _check_entry(where: str, entry) -> None:
    if not isinstance(entry, dict):
        raise GraphError(f"{where} must be a mapping")
    unknown = sorted(set(entry) - NODE_KEYS)
    if unknown:
        raise GraphError(f"{where}: unknown fields {unknown} (known: {sorted(NODE_KEYS)})")
    for key in ("package", "executable"):
        if not isinstance(entry.get(key), str) or not entry[key]:
            raise GraphError(f"{where} needs a {key}")
    for key, kind in (("parameters", dict), ("remaps", dict), ("params_files", list)):
        if not isinstance(entry.get(key, kind()), kind):
            raise GraphError(f"{where}: {key} must be a {kind.__name__}")
    delay = entry.get("respawn_delay", 1.0)
    if not isinstance(delay, (int, float)) or delay < 0:
        raise GraphError(f"{where}: respawn_delay must be a number >= 0")


def _node(path: Path, name: str, entry, overrides: dict) -> NodeSpec:
    where = f"{path}: node {name!r}"
    _check_entry(where, entry)
    parameters = {key: _package_path(where, value) if isinstance(value, str)
                  and value.startswith("package://") else value
                  for key, value in {**entry.get("parameters", {}), **overrides}.items()}
    return NodeSpec(name, entry["package"], entry["executable"],
                    tuple(_params_file(path, where, f) for f in entry.get("params_files", [])),
                    parameters, dict(entry.get("remaps", {})), bool(entry.get("respawn", False)),
                    float(entry.get("respawn_delay", 1.0)), bool(entry.get("required", True)))


def _package_path(where: str, spec: str) -> str:
    package, _, relative = spec.removeprefix("package://").partition("/")
    try:
        resolved = Path(installed_file(package, relative))
    except LookupError:
        raise GraphError(f"{where}: package {package!r} is not installed") from None
    if not resolved.exists():
        raise GraphError(f"{where}: {spec} ({resolved}) does not exist")
    return str(resolved)


def _params_file(graph: Path, where: str, spec: str) -> str:
    if spec.startswith("package://"):
        return _package_path(where, spec)
    resolved = (graph.parent / spec).resolve()
    if not resolved.is_file():
        raise GraphError(f"{where}: parameter file {spec} ({resolved}) does not exist")
    return str(resolved)


def parse_overrides(items: list[str]) -> dict[str, dict]:
    """``node.parameter:=value`` strings (values YAML) as {node: {parameter: value}}."""
    out: dict[str, dict] = {}
    for item in items:
        key, sep, value = item.partition(":=")
        node, dot, parameter = key.partition(".")
        if not sep or not dot or not node or not parameter:
            raise GraphError(f"override {item!r} is not node.parameter:=value")
        out.setdefault(node, {})[parameter] = yaml.safe_load(value)
    return out
