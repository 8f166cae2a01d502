"""The KiloOSF models of a scene's objects, stacked so a render works on all of them at once.

A render meets every object's rays and samples. Object by object, each step (a march's lookup,
a network layer) is a call per object, and a call costs about half a millisecond beyond its
data. Stacked (object i's grid cells and networks after those of the objects before it), each
step is one call for the whole scene, every ray or sample taking its own object's grid or
networks. A stack is kept while the models' parameters and grids are the same tensors, unchanged.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import replace

import torch
import torch.nn.functional as F

from osf_perception.kiloosf.model import (
    SOLID,
    GridLookup,
    KiloOSF,
    colour_networks,
    position_networks,
)
from osf_perception.kiloosf.tiny_mlps import Blocks, grouped_linear

LAYERS = ("layer1", "layer2", "density_feature", "colour_hidden", "colour_out")
_KEPT = 4            # scenes whose stacks are kept (the estimator's, a benchmark's, a test's)
_stacks: OrderedDict = OrderedDict()


class StackedLookup:
    """``GridLookup``s of several grids as one: each point reads the grid of its row's object."""

    def __init__(self, lookups: list[GridLookup]):
        sizes = torch.tensor([t.values.numel() for t in lookups])
        if int(sizes.sum()) >= 2 ** 24:
            raise ValueError("stacked grids too large for float32 flat indices")
        self.values = torch.cat([t.values for t in lookups])
        self.origin = torch.stack([t.origin for t in lookups])               # (N, 3)
        self.size = torch.tensor([t.size for t in lookups])                  # (N,)
        self.top = torch.stack([t.top for t in lookups])                     # (N, 3)
        self.strides = torch.stack([t.strides for t in lookups])
        self.offset = (torch.cumsum(sizes, 0) - sizes).float()

    def __call__(self, points: torch.Tensor, obj: torch.Tensor) -> torch.Tensor:
        """Values at points (R, S, 3) whose rows belong to objects ``obj`` (R,)."""
        size = self.size.index_select(0, obj)[:, None, None]
        ijk = torch.floor((points - self.origin.index_select(0, obj)[:, None]) / size).add_(1)
        return self._read(ijk, obj)

    def along(self, origins: torch.Tensor, dirs: torch.Tensor, t: torch.Tensor,
              obj: torch.Tensor) -> torch.Tensor:
        """Values at origins + dirs * t (R, S) along rays (R, 3) of objects ``obj`` (R,): the
        rays moved into grid units once, so each sample costs a multiply-add (a march's many)."""
        size = self.size.index_select(0, obj)[:, None]
        start = (origins - self.origin.index_select(0, obj)) / size + 1
        return self._read(torch.floor(torch.addcmul(start[:, None], (dirs / size)[:, None],
                                                    t[..., None])), obj)

    def _read(self, ijk: torch.Tensor, obj: torch.Tensor) -> torch.Tensor:
        """Values at bordered-grid cells ijk (R, S, 3), clamped into the stored grid (its
        border: outside), NaN read as the border."""
        ijk = torch.minimum(ijk.clamp_(min=0), self.top.index_select(0, obj)[:, None])
        flat = torch.baddbmm(self.offset.index_select(0, obj)[:, None, None], ijk.nan_to_num_(0.0),
                             self.strides.index_select(0, obj)[..., None])
        return self.values.index_select(0, flat.long().reshape(-1)).reshape(ijk.shape[:-1])


def _shape(model: KiloOSF) -> tuple:
    c = model.config
    return (c.position_frequencies, c.direction_frequencies, c.hidden, c.feature,
            c.colour_hidden)


class SceneModels:
    """What rendering asks of each object's model, for the rays and samples of all of them:
    ``first_hit``'s grids (per object: box, cell and voxel size, coarse and fine occupancy),
    ``KiloOSF.geometry`` and ``scattering_encoded``."""

    def __init__(self, models: list[KiloOSF]):
        shapes = {_shape(m) for m in models}
        if len(shapes) > 1:
            raise ValueError(f"the models of one scene must share their networks' shape "
                             f"(frequencies, widths); these have {sorted(shapes)} "
                             f"({', '.join(m.name for m in models)})")
        self.models = list(models)
        # The networks' shape, and the largest block, apply to all of them.
        self.config = replace(models[0].config, block=max(m.config.block for m in models))
        self.grid_min = torch.stack([m.grid_min for m in models])
        self.grid_max = torch.stack([m.grid_max for m in models])
        self.cell_size = torch.tensor([m.cell_size for m in models])
        self.voxel_size = torch.tensor([m.voxel_size for m in models])
        self.coarse = StackedLookup([m.lookup("coarse") for m in models])
        self.fine = StackedLookup([m.lookup("fine") for m in models])
        self.owners = StackedLookup([m.lookup("owners") for m in models])
        counts = [max(m.networks, 1) for m in models]
        first = torch.tensor([sum(counts[:i]) for i in range(len(models))])
        # Each object's network codes moved to its place in the stack (EMPTY, SOLID kept).
        self.owners.values = torch.where(
            self.owners.values >= 0, self.owners.values + torch.repeat_interleave(
                first, torch.tensor([m.lookup("owners").values.numel() for m in models])),
            self.owners.values)
        self.networks = sum(counts)
        self.centre = (self.grid_min + self.grid_max) / 2
        self.half_extent = torch.tensor([m._half_extent for m in models])
        self.solid = torch.tensor([m.config.solid_density / m.voxel_size for m in models])
        self.weights = {name: tuple(
            torch.cat(ws) if len(ws) > 1 else ws[0] for ws in
            ([getattr(m, name).weight for m in models], [getattr(m, name).bias for m in models]))
            for name in LAYERS}

    def _layer(self, name: str, x: torch.Tensor, blocks: Blocks) -> torch.Tensor:
        weight, bias = self.weights[name]
        return grouped_linear(x, weight, bias, blocks)

    def geometry(self, points: torch.Tensor, obj: torch.Tensor):
        """Density (R * S,) per metre, feature (R * S, F) and owning network (R * S,) (into the
        stack; EMPTY or SOLID) at object-frame points (R, S, 3), row r of object ``obj[r]``."""
        net = self.owners(points, obj).reshape(-1)
        x = (points - self.centre.index_select(0, obj)[:, None]) \
            / self.half_extent.index_select(0, obj)[:, None, None]
        n, s = net.shape[0], points.shape[1]
        density = torch.where(net == SOLID, self.solid.index_select(0, obj).repeat_interleave(s),
                              torch.zeros(n))
        feature = torch.zeros(n, self.config.feature)
        have = torch.nonzero(net >= 0).squeeze(1)
        if have.numel() == 0:
            return density, feature, net
        out = position_networks(self._layer, x.reshape(-1, 3).index_select(0, have),
                                net.index_select(0, have), self.networks, self.config)
        voxel = self.voxel_size.index_select(0, obj).repeat_interleave(s).index_select(0, have)
        density.index_put_((have,), F.softplus(out[:, 0] - 1.0) / voxel)
        feature.index_put_((have,), out[:, 1:])
        return density, feature, net

    def scattering_encoded(self, feature: torch.Tensor, owner: torch.Tensor,
                           directions: torch.Tensor) -> torch.Tensor:
        """RGB (N, 3) of samples with ``geometry``'s features and owners, from
        ``KiloOSF.encode_directions``' encoding of their directions."""
        return colour_networks(self._layer, feature, owner, directions, self.networks,
                               self.config)


def scene_models(models: list[KiloOSF]) -> SceneModels:
    """The stack of ``models``, made again when a parameter or grid was replaced or changed in
    place (training, ``load_state_dict``, ``refine_by_density``). An entry holds its tensors, so
    their ids stay theirs while it is kept."""
    tensors = [t for m in models for t in (*m.parameters(), m.occupancy, m.cell_net)]
    key = tuple((id(t), t._version) for t in tensors)
    entry = _stacks.get(key)
    if entry is None:
        entry = (tensors, SceneModels(models))
        _stacks[key] = entry
        while len(_stacks) > _KEPT:
            _stacks.popitem(last=False)
    else:
        _stacks.move_to_end(key)
    return entry[1]
