"""The PropNet dynamics: one action's motion of every object, from the scene graph.

step: features -> normalise -> encode nodes and edges -> 3 propagation steps -> predict each
object's normalised motion -> de-normalise -> move the objects.

Heading frames (ours; the appendix leaves the edge inputs and the motion's frame open): each
edge is told, besides the table-frame offset, the offset and the pusher's action in its
receiver's heading frame (the object's yaw), and each object's motion is predicted in its own
heading frame, then turned into the table frame. A push then looks the same to the network
whichever way the object faces: it learns how a box moves when struck on a face, not that for
every yaw anew, which the appendix's random walk (contact in ~5% of the object-steps) gives
too few examples of. An object that no path of edges
(at most as long as the propagation steps) joins to the pusher is left where it is: only the
pusher brings motion, and the edge rule is what says two bodies may touch within one action
(else the network's small output noise would drift every object at rest, most of them at any
time). The pusher is moved by its
action integrated over the action duration (kept in the workspace), never by the network.
Normalisation statistics of the inputs and motions are buffers, saved with the weights.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import torch
from torch import nn

from osf_common.model_files import read_model_file, write_model_file
from osf_planner.propnet.encoder import EdgeEncoder, NodeEncoder
from osf_planner.propnet.graph import (
    INVARIANT_INPUTS,
    NODE_FEATURES,
    edges,
    headings,
    node_features,
    node_inputs,
    pusher_box,
)
from osf_planner.propnet.predictor import MOTION_DIMS, NodePredictor
from osf_planner.propnet.propagator import EdgePropagator, NodePropagator
from osf_planner.propnet.rotations import (
    from_heading_motion,
    quat_multiply,
    rotvec_to_quat,
    to_heading,
    yaw_of,
)

FILE_FORMAT, FILE_VERSION = "osf-push/propnet", 3     # 2: heading frames; 3: box orientation
OFFSET_SCALE = 0.1   # metres: edge offsets enter the edge encoder in tenths of a metre
ACTION_SCALE = 0.3   # m/s: the action bound
EDGE_GEOMETRY = 8    # offset in the table frame (3) and in the receiver's heading frame (3),
                     # the pusher's action in the receiver's heading frame (2)
INVARIANT_GEOMETRY = 7  # the offset in the receiver's frame (3), the sender's heading in it
                        # (cos, sin), the pusher's action in it (2)


def model_path(cache: Path, preset: str) -> Path:
    """Where ``train_dynamics --preset <preset>`` saves the model under a cache folder."""
    return Path(cache) / "dynamics" / f"propnet.{preset}.pt"


class DynamicsFileError(RuntimeError):
    """A dynamics model file that is missing, damaged or of another version."""


@dataclass(frozen=True)
class DynamicsConfig:
    hidden: int = 128                   # appendix section 4
    propagation_steps: int = 3          # appendix section 4
    edge_margin: float = 0.03           # appendix section 4
    action_duration: float = 50 / 240   # appendix section 8
    pusher_radius: float = 0.01
    pusher_height: float = 0.10
    workspace: tuple[float, float, float, float] = (-0.4, 0.4, -0.4, 0.4)
    skip_unreached: bool = True         # scenes where the pusher reaches nothing skip the net
    invariant: bool = False             # ours, off: the network sees nothing of where the
                                        # scene lies or faces on the table (graph.node_inputs)


class PropNetDynamics(nn.Module):
    def __init__(self, config: DynamicsConfig | None = None):
        super().__init__()
        self.config = c = config or DynamicsConfig()
        inputs = INVARIANT_INPUTS if c.invariant else NODE_FEATURES
        self.node_encoder = NodeEncoder(inputs, c.hidden)
        self.edge_encoder = EdgeEncoder(inputs, c.hidden,
                                        INVARIANT_GEOMETRY if c.invariant else EDGE_GEOMETRY)
        self.edge_propagator = EdgePropagator(c.hidden)
        self.node_propagator = NodePropagator(c.hidden)
        self.predictor = NodePredictor(c.hidden, MOTION_DIMS)
        self.register_buffer("input_mean", torch.zeros(inputs))
        self.register_buffer("input_std", torch.ones(inputs))
        self.register_buffer("motion_mean", torch.zeros(MOTION_DIMS))
        self.register_buffer("motion_std", torch.ones(MOTION_DIMS))
        self._pusher_box = pusher_box(c.pusher_radius, c.pusher_height)

    def set_normalisation(self, input_mean, input_std, motion_mean, motion_std) -> None:
        """Per-dimension statistics of the training data (std floored so constants pass)."""
        self.input_mean.copy_(torch.as_tensor(input_mean, dtype=torch.float32))
        self.input_std.copy_(torch.as_tensor(input_std, dtype=torch.float32).clamp(min=1e-3))
        self.motion_mean.copy_(torch.as_tensor(motion_mean, dtype=torch.float32))
        self.motion_std.copy_(torch.as_tensor(motion_std, dtype=torch.float32).clamp(min=1e-5))

    def graph(self, poses, pusher, action, bbox_min, bbox_max
              ) -> tuple[torch.Tensor, torch.Tensor]:
        """The scene graph of one step: node features (B, N + 1, 16), adjacency (B, N + 1,
        N + 1)."""
        feats = node_features(poses, pusher, action, bbox_min, bbox_max, self._pusher_box,
                              self.config.invariant)
        return feats, edges(feats, self.config.edge_margin)

    def motion(self, feats: torch.Tensor, adj: torch.Tensor,
               keep: torch.Tensor | None = None) -> torch.Tensor:
        """(B, N, 6) normalised motion of every object over one action in its heading frame,
        from the node features (B, N + 1, 16) and the adjacency (B, N + 1, N + 1). ``keep``
        (B, N + 1): the nodes to compute, a union of connected components (effects travel
        only along edges, so their motions are the same as from the whole graph); the others'
        motions are zero."""
        b, m, _ = feats.shape
        if keep is None:
            keep = torch.ones(b, m, dtype=torch.bool)
        nodes = torch.nonzero(keep.reshape(-1)).squeeze(1)
        compact = torch.full((b * m,), -1, dtype=torch.long)
        compact[nodes] = torch.arange(nodes.numel())
        bi, ri, si = torch.nonzero(adj & keep[:, :, None], as_tuple=True)
        receivers, senders = bi * m + ri, bi * m + si
        positions = feats[..., :3].reshape(b * m, 3)
        offsets = (positions.index_select(0, receivers)
                   - positions.index_select(0, senders)) / OFFSET_SCALE
        action = feats[..., 7:9].reshape(b * m, 2).index_select(0, receivers) / ACTION_SCALE
        frame = headings(feats) if self.config.invariant else None
        if frame is not None:
            flat = frame.reshape(b * m)
            heading = flat.index_select(0, receivers)
            turn = flat.index_select(0, senders) - heading
            geometry = torch.cat([to_heading(offsets[:, :2], heading), offsets[:, 2:],
                                  torch.cos(turn)[:, None], torch.sin(turn)[:, None],
                                  to_heading(action, heading)], -1)
        else:
            heading = yaw_of(feats[..., 3:7]).reshape(b * m).index_select(0, receivers)
            geometry = torch.cat([offsets, to_heading(offsets[:, :2], heading), offsets[:, 2:],
                                  to_heading(action, heading)], -1)
        receivers, senders = compact[receivers], compact[senders]
        inputs = node_inputs(feats, self.config.invariant, frame)
        x = ((inputs - self.input_mean) / self.input_std).reshape(b * m, -1).index_select(0, nodes)
        node_code = self.node_encoder(x)
        edge_code = self.edge_encoder(x, geometry, receivers, senders)
        edge_fixed = self.edge_propagator.fixed(edge_code)
        node_fixed = self.node_propagator.fixed(node_code)
        effect = None  # zeros before the first step
        for _ in range(self.config.propagation_steps):
            edge_effect = self.edge_propagator(edge_fixed, effect, receivers, senders)
            effect = self.node_propagator(node_fixed, effect, edge_effect, receivers)
        out = self.predictor(effect)
        full = torch.zeros(b * m, out.shape[1]).index_copy(0, nodes, out)
        return full.reshape(b, m, -1)[:, :-1]

    def linked(self, adj: torch.Tensor, hops: int | None = None) -> torch.Tensor:
        """(B, N + 1) nodes joined to the pusher (the last node, included) by a path of at
        most ``hops`` edges; all hops (None): the pusher's connected component."""
        a = adj.float()
        reach = torch.zeros(a.shape[:2])
        reach[:, -1] = 1.0
        for _ in range(a.shape[1] - 1 if hops is None else hops):
            reach = torch.clamp(reach + (a @ reach[..., None])[..., 0], max=1.0)
        return reach > 0

    def reached(self, adj: torch.Tensor) -> torch.Tensor:
        """(B, N) objects joined to the pusher by a path of edges no longer than the number
        of propagation steps: the only ones a push can reach within one action."""
        return self.linked(adj, self.config.propagation_steps)[:, :-1]

    def step(self, poses, pusher, action, bbox_min, bbox_max):
        """One action: (B, N, 7) poses and (B, 3) pusher after ``action`` (B, 2). Only the
        scenes where the pusher reaches some object go through the network, and of those only
        the pusher's connected component (the rest cannot move)."""
        feats, adj = self.graph(poses, pusher, action, bbox_min, bbox_max)
        moving = self.reached(adj)
        keep = None
        if self.config.skip_unreached:
            active = torch.nonzero(moving.any(1)).squeeze(1)
            keep = self.linked(adj[active])
        else:
            active = torch.arange(poses.shape[0])
        local = torch.zeros(*poses.shape[:2], MOTION_DIMS)
        if active.numel():
            motion = self.motion(feats[active], adj[active], keep)
            local = local.index_copy(0, active, motion * self.motion_std + self.motion_mean)
        heading = yaw_of(feats[:, :-1, 3:7])          # of the orientation the network saw
        real = from_heading_motion(local, heading) * moving[..., None]
        position = poses[..., :3] + real[..., :3]
        quat = quat_multiply(rotvec_to_quat(real[..., 3:]), poses[..., 3:])
        quat = quat / torch.linalg.norm(quat, dim=-1, keepdim=True)
        return torch.cat([position, quat], -1), self.move_pusher(pusher, action)

    def move_pusher(self, pusher: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        x0, x1, y0, y1 = self.config.workspace
        xy = pusher[..., :2] + action * self.config.action_duration
        xy = torch.stack([xy[..., 0].clamp(x0, x1), xy[..., 1].clamp(y0, y1)], -1)
        return torch.cat([xy, pusher[..., 2:]], -1)

    def rollout(self, poses, pusher, actions, bbox_min, bbox_max):
        """Poses (B, T, N, 7) and pusher positions (B, T, 3) after each of ``actions``
        (B, T, 2), the model fed its own predictions."""
        out_poses, out_pusher = [], []
        for t in range(actions.shape[1]):
            poses, pusher = self.step(poses, pusher, actions[:, t], bbox_min, bbox_max)
            out_poses.append(poses)
            out_pusher.append(pusher)
        return torch.stack(out_poses, 1), torch.stack(out_pusher, 1)

    # --- files -----------------------------------------------------------------------------
    def save(self, path: str | Path, report: dict | None = None) -> None:
        write_model_file(path, FILE_FORMAT, FILE_VERSION, {
            "config": asdict(self.config), "state": self.state_dict(), "report": report or {}})

    @classmethod
    def load(cls, path: str | Path) -> PropNetDynamics:
        doc = read_model_file(path, FILE_FORMAT, FILE_VERSION, "dynamics model",
                              "train_dynamics", DynamicsFileError)
        config = doc["config"]
        config["workspace"] = tuple(config["workspace"])
        config.setdefault("invariant", False)       # files from before the choice
        model = cls(DynamicsConfig(**config))
        model.load_state_dict(doc["state"])
        model.report = doc.get("report", {})
        return model.eval()

