"""One object's KiloOSF: a grid of tiny MLPs over its box, and the model file.

Each cell of a grid with ``cells_longest_axis`` cells along the box's longest axis owns a tiny
MLP: encoded position -> 2 hidden layers -> density and a feature; [feature, encoded view
direction, encoded light direction] -> hidden layer -> RGB scattering (design card, "Known shape of
KiloOSF"). Only cells the object's surface passes through carry a network: empty cells have zero
density, cells deep inside the object a constant high one (no ray that is still transparent ever
reaches them). A finer occupancy grid (``occupancy_per_cell`` voxels per cell edge) tells renderers
where to sample and gives the object's bounding box.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from osf_common.model_files import read_model_file, write_model_file
from osf_perception.kiloosf.encoding import encoded_size, file_order, frequency_encoding
from osf_perception.kiloosf.tiny_mlps import Blocks, GroupedLinear

FILE_FORMAT = "osf-push-kiloosf"
FILE_VERSION = 1
EMPTY, SOLID = -1, -2  # cell_net codes of cells without a network


@dataclass(frozen=True)
class KiloOSFConfig:
    cells_longest_axis: int = 16    # design card: 16 cells on the longest bbox axis
    occupancy_per_cell: int = 4     # occupancy voxels per cell edge (64 on the longest axis)
    position_frequencies: int = 10  # design card
    direction_frequencies: int = 4  # design card, for view and light directions
    hidden: int = 32                # KiloNeRF's tiny-network width
    feature: int = 32
    colour_hidden: int = 32
    block: int = 32                 # samples per block in grouped evaluation
    solid_density: float = 50.0     # per voxel, inside the object where no network is
    # The quadrature the density is fitted with, so every render uses it: samples stratified
    # over a window from before to after a ray's first occupied voxel, in voxels (ours). Files
    # without these fields were fitted with these defaults.
    window_before: float = 1.0
    window_after: float = 4.0
    samples: int = 12

    def __post_init__(self):
        if self.samples < 1 or self.window_before < 0 or self.window_after <= 0:
            raise ValueError(f"a sample window needs samples >= 1, window_before >= 0 and "
                             f"window_after > 0, not {self.samples}, {self.window_before}, "
                             f"{self.window_after}")

    @property
    def occupancy_longest_axis(self) -> int:
        return self.cells_longest_axis * self.occupancy_per_cell


MODEL_FOLDER = "kiloosf"   # under the cache folder


def model_file(name: str, preset: str) -> str:
    return f"{name}.{preset}.kiloosf.pt"


def model_path(cache: Path, name: str, preset: str) -> Path:
    """Where ``train_kiloosf --object <name> --preset <preset>`` saves the model."""
    return Path(cache) / MODEL_FOLDER / model_file(name, preset)


class ModelFileError(RuntimeError):
    """A KiloOSF file that is missing, corrupt, or not what was asked for."""


class KiloOSF(nn.Module):
    """The scattering function of one object, in its own frame (metres)."""

    def __init__(self, name: str, grid_min, grid_max, occupancy: torch.Tensor,
                 config: KiloOSFConfig | None = None):
        super().__init__()
        self.name = name
        self.config = cfg = config or KiloOSFConfig()
        grid_min = torch.as_tensor(grid_min, dtype=torch.float32)
        grid_max = torch.as_tensor(grid_max, dtype=torch.float32)
        self.cell_size = float((grid_max - grid_min).max()) / cfg.cells_longest_axis
        self.voxel_size = self.cell_size / cfg.occupancy_per_cell
        cell_dims = torch.ceil((grid_max - grid_min) / self.cell_size - 1e-6).long().clamp(min=1)
        occupancy = torch.as_tensor(occupancy, dtype=torch.bool)
        if tuple(occupancy.shape) != tuple((cell_dims * cfg.occupancy_per_cell).tolist()):
            raise ValueError(f"occupancy grid of shape {tuple(occupancy.shape)} does not fit a "
                             f"{tuple(cell_dims.tolist())} cell grid")
        self.register_buffer("grid_min", grid_min)
        self.register_buffer("grid_max", grid_min + cell_dims * self.cell_size)
        self.register_buffer("cell_dims", cell_dims)
        self.register_buffer("occupancy", occupancy)
        # Where the learned density is opaque; the silhouettes' geometry (see refine_by_density).
        self.register_buffer("dense_occupancy", occupancy.clone())
        cell_net = _assign_networks(occupancy, cfg.occupancy_per_cell)
        self.register_buffer("cell_net", cell_net)
        self.networks = int(cell_net.max()) + 1 if (cell_net >= 0).any() else 0
        pos_in = encoded_size(3, cfg.position_frequencies)
        dir_in = encoded_size(3, cfg.direction_frequencies)
        n = max(self.networks, 1)
        self.layer1 = GroupedLinear(n, pos_in, cfg.hidden)
        self.layer2 = GroupedLinear(n, cfg.hidden, cfg.hidden)
        self.density_feature = GroupedLinear(n, cfg.hidden, 1 + cfg.feature)
        self.colour_hidden = GroupedLinear(n, cfg.feature + 2 * dir_in, cfg.colour_hidden)
        self.colour_out = GroupedLinear(n, cfg.colour_hidden, 3)
        self._half_extent = float((self.grid_max - self.grid_min).max()) / 2
        # Drawn in the files' order of inputs, so a seed gives the model it gave before.
        with torch.no_grad():
            self._load_weights({k: v.clone() for k, v in self._weights().items()})

    # --- geometry ---------------------------------------------------------------------------
    @property
    def bbox(self) -> tuple[np.ndarray, np.ndarray]:
        """Object-frame bounding box of the occupied voxels (min, max), metres."""
        idx = torch.nonzero(self.occupancy)
        if idx.numel() == 0:
            centre = ((self.grid_min + self.grid_max) / 2).numpy()
            return centre, centre
        lo = self.grid_min + idx.min(0).values * self.voxel_size
        hi = self.grid_min + (idx.max(0).values + 1) * self.voxel_size
        return lo.numpy().astype(np.float64), hi.numpy().astype(np.float64)

    def occupied(self, points: torch.Tensor, coarse: bool = False) -> torch.Tensor:
        """Whether object-frame points (N, 3) lie in an occupied voxel; False outside the grid.
        ``coarse``: in a cell holding an occupied voxel, grown by one cell (a safe first pass for
        marching)."""
        return self.lookup("coarse" if coarse else "fine")(points)

    def lookup(self, kind: str) -> GridLookup:
        """The table behind ``occupied`` ("fine", "coarse") or ``owners`` ("owners")."""
        if kind == "coarse":
            return self._lookup(kind, self.occupancy, self.cell_size, False, self._grown_cells)
        if kind == "fine":
            return self._lookup(kind, self.occupancy, self.voxel_size, False)
        if kind == "owners":
            return self._lookup(kind, self.cell_net, self.cell_size, EMPTY)
        raise ValueError(f"no lookup {kind!r}: 'fine', 'coarse' or 'owners'")

    def _grown_cells(self, occupancy: torch.Tensor) -> torch.Tensor:
        """Cells holding any occupied voxel, grown by one cell."""
        per = self.config.occupancy_per_cell
        occ = F.max_pool3d(occupancy.float()[None, None], per, stride=per)
        return F.max_pool3d(occ, 3, stride=1, padding=1)[0, 0] > 0

    def _lookup(self, kind: str, source: torch.Tensor, size: float, border,
                grid_of=None) -> GridLookup:
        """The lookup table of ``kind`` over ``grid_of(source)`` (or ``source``), rebuilt when
        ``source`` (a buffer) was replaced."""
        cache = self.__dict__.setdefault("_lookups", {})
        cached = cache.get(kind)
        if cached is None or cached[0] is not source:
            grid = source if grid_of is None else grid_of(source)
            cached = (source, GridLookup(grid, self.grid_min, size, border))
            cache[kind] = cached
        return cached[1]

    @torch.no_grad()
    def refine_by_density(self, threshold: float = 1.0) -> None:
        """Keep, of the occupied voxels, those whose centre is opaque (density x voxel >=
        ``threshold``): carving leaves the occupancy up to a voxel too big, the density does not."""
        idx = torch.nonzero(self.occupancy)
        dense = torch.zeros_like(self.occupancy)
        if idx.numel():
            centres = self.grid_min + (idx.float() + 0.5) * self.voxel_size
            density = torch.cat([self(c)[0] for c in torch.split(centres, 65536)])
            keep = density * self.voxel_size >= threshold
            dense[tuple(idx[keep].T)] = True
        self.dense_occupancy = dense

    def surface_voxels(self, voxels_per_cell: int | None = None) -> tuple[torch.Tensor, float]:
        """Centres (M, 3) of opaque voxels with a non-opaque face neighbour (the visible shell),
        and the voxels' size. ``voxels_per_cell`` coarser than the occupancy's merges its voxels
        into voxels that many to a cell edge, each opaque where most of its own are."""
        occ, size = self.dense_occupancy, self.voxel_size
        factor = self.config.occupancy_per_cell // (voxels_per_cell or
                                                    self.config.occupancy_per_cell)
        if factor > 1:
            share = F.avg_pool3d(occ[None, None].float(), factor, stride=factor)[0, 0]
            occ, size = share > 0.5, size * factor
        padded = F.pad(occ[None, None].float(), (1, 1, 1, 1, 1, 1))[0, 0] > 0
        interior = occ.clone()
        for axis in range(3):
            for shift in (-1, 1):
                interior &= torch.roll(padded, shift, axis)[1:-1, 1:-1, 1:-1]
        idx = torch.nonzero(occ & ~interior).float()
        return self.grid_min + (idx + 0.5) * size, size

    # --- the quadrature ---------------------------------------------------------------------
    @property
    def sample_step(self) -> float:
        """Metres between samples along a ray (alpha = 1 - exp(-density x step))."""
        cfg = self.config
        return (cfg.window_before + cfg.window_after) * self.voxel_size / cfg.samples

    def sample_distances(self, t_hit: torch.Tensor) -> torch.Tensor:
        """(R, K) distances of a ray's samples along it, from its first hit t_hit (R,)."""
        cfg = self.config
        span = (cfg.window_before + cfg.window_after) * self.voxel_size
        offsets = (torch.arange(cfg.samples, dtype=torch.float32) + 0.5) / cfg.samples * span
        return t_hit[:, None] - cfg.window_before * self.voxel_size + offsets

    # --- the scattering function ------------------------------------------------------------
    def owners(self, points: torch.Tensor) -> torch.Tensor:
        """The cell code of each object-frame point: network index, EMPTY or SOLID."""
        return self.lookup("owners")(points)

    def geometry(self, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Density (N,) per metre, feature (N, F) and owner (N,) at object-frame points."""
        cfg = self.config
        n = points.shape[0]
        net = self.owners(points)
        density = torch.where(net == SOLID, cfg.solid_density / self.voxel_size,
                              torch.zeros(n, dtype=points.dtype))
        feature = torch.zeros(n, cfg.feature, dtype=points.dtype)
        have = torch.nonzero(net >= 0).squeeze(1)
        if have.numel() == 0:
            return density, feature, net
        x = (points.index_select(0, have) - (self.grid_min + self.grid_max) / 2) / self._half_extent
        out = position_networks(self._layer, x, net.index_select(0, have), self.networks, cfg)
        density = density.index_put((have,), F.softplus(out[:, 0] - 1.0) / self.voxel_size)
        feature = feature.index_put((have,), out[:, 1:])
        return density, feature, net

    def scattering(self, feature: torch.Tensor, owner: torch.Tensor, view_dirs: torch.Tensor,
                   light_dirs: torch.Tensor) -> torch.Tensor:
        """RGB (N, 3) scattered toward ``view_dirs`` under light from ``light_dirs`` (unit
        vectors in the object frame, pointing from the sample to the camera and the light)."""
        return self.scattering_encoded(feature, owner, self.encode_directions(view_dirs,
                                                                              light_dirs))

    def encode_directions(self, view_dirs: torch.Tensor, light_dirs: torch.Tensor) -> torch.Tensor:
        """(N, 2 * encoded direction) what the colour network sees of the directions. A renderer
        encodes them once per ray and object, not once per sample: they are the same along it."""
        f = self.config.direction_frequencies
        return torch.cat([frequency_encoding(view_dirs, f), frequency_encoding(light_dirs, f)],
                         -1)

    def scattering_encoded(self, feature: torch.Tensor, owner: torch.Tensor,
                           directions: torch.Tensor) -> torch.Tensor:
        """``scattering`` from ``encode_directions``' encoding of the directions."""
        return colour_networks(self._layer, feature, owner, directions, self.networks,
                               self.config)

    def _layer(self, name: str, x: torch.Tensor, blocks: Blocks) -> torch.Tensor:
        return getattr(self, name)(x, blocks)

    def forward(self, points: torch.Tensor, view_dirs: torch.Tensor | None = None,
                light_dirs: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Density (N,) per metre and RGB (N, 3) at object-frame points; RGB is None without
        directions (the density-only path)."""
        density, feature, owner = self.geometry(points)
        if view_dirs is None:
            return density, None
        return density, self.scattering(feature, owner, view_dirs, light_dirs)

    # --- file -------------------------------------------------------------------------------
    def _weights(self) -> dict[str, torch.Tensor]:
        return {k: v for k, v in self.state_dict().items()
                if k.startswith(("layer", "density", "colour"))}

    def _file_rows(self) -> dict[str, torch.Tensor]:
        """Per weight taking an encoding: the index of each file row among this model's input
        columns (files keep each frequency's sines and cosines together; see file_order)."""
        cfg = self.config
        directions = file_order(3, cfg.direction_frequencies)
        size = directions.numel()
        return {"layer1.weight": file_order(3, cfg.position_frequencies),
                "colour_hidden.weight": torch.cat([torch.arange(cfg.feature),
                                                   cfg.feature + directions,
                                                   cfg.feature + size + directions])}

    def _file_weights(self) -> dict[str, torch.Tensor]:
        rows = self._file_rows()
        return {k: v.index_select(1, rows[k]) if k in rows else v
                for k, v in self._weights().items()}

    def _load_weights(self, weights: dict[str, torch.Tensor]) -> None:
        """Take weights in the files' row order."""
        rows = self._file_rows()
        ours = {}
        for k, v in weights.items():
            if k in rows:
                v = torch.empty_like(v).index_copy_(1, rows[k], v)
            ours[k] = v
        self.load_state_dict(ours, strict=False)

    def save(self, path: str | Path, report: dict | None = None) -> None:
        """Write the versioned model file atomically (object name, bbox, occupancy, config)."""
        lo, hi = self.bbox
        write_model_file(path, FILE_FORMAT, FILE_VERSION, {
            "name": self.name, "config": dataclasses.asdict(self.config),
            "bbox_min": lo.tolist(), "bbox_max": hi.tolist(), "grid_min": self.grid_min.tolist(),
            "grid_max": self.grid_max.tolist(), "occupancy": self.occupancy.clone(),
            "dense_occupancy": self.dense_occupancy.clone(),
            # Half precision on disk halves the file; renders change by under 1/255.
            "weights": {k: v.half() for k, v in self._file_weights().items()},
            "report": report or {}})

    @classmethod
    def load(cls, path: str | Path, expected_name: str | None = None) -> KiloOSF:
        doc = read_model_file(path, FILE_FORMAT, FILE_VERSION, "KiloOSF model",
                              "train_kiloosf --object <name>", ModelFileError)
        if expected_name is not None and doc.get("name") != expected_name:
            raise ModelFileError(f"{path} holds the model of {doc.get('name')!r}, not "
                                 f"{expected_name!r}")
        try:
            model = cls(doc["name"], doc["grid_min"], doc["grid_max"], doc["occupancy"],
                        KiloOSFConfig(**doc["config"]))
            model._load_weights({k: v.float() for k, v in doc["weights"].items()})
            model.dense_occupancy = torch.as_tensor(doc["dense_occupancy"], dtype=torch.bool)
            if model.dense_occupancy.shape != model.occupancy.shape:
                raise ValueError("dense_occupancy and occupancy differ in shape")
            missing = set(model._weights()) - set(doc["weights"])
            if missing:
                raise KeyError(f"weights missing: {sorted(missing)}")
        except (KeyError, TypeError, ValueError, RuntimeError, IndexError) as err:
            raise ModelFileError(f"{path} does not match its own description: {err}") from None
        model.report = doc.get("report", {})
        model.eval()
        return model

    def size_bytes(self) -> int:
        return sum(p.numel() * p.element_size() for p in self.parameters()) + \
            self.occupancy.numel() // 8


def position_networks(layer, x: torch.Tensor, owner: torch.Tensor, networks: int,
                      cfg: KiloOSFConfig) -> torch.Tensor:
    """(N, 1 + F) raw density and feature of normalised positions x (N, 3), each through its
    network ``owner`` (N,) of ``networks``; ``layer(name, x, blocks)`` applies a named layer
    (one model's, or a scene's stack of them)."""
    blocks = Blocks(owner, networks, cfg.block)
    h = blocks.pack(frequency_encoding(x, cfg.position_frequencies))
    h = F.relu(layer("layer1", h, blocks))
    h = F.relu(layer("layer2", h, blocks))
    return blocks.unpack(layer("density_feature", h, blocks))


def colour_networks(layer, feature: torch.Tensor, owner: torch.Tensor, directions: torch.Tensor,
                    networks: int, cfg: KiloOSFConfig) -> torch.Tensor:
    """RGB (N, 3) of samples from their features, owners (EMPTY and SOLID give grey) and
    encoded directions, through ``layer`` as in ``position_networks``."""
    rgb = torch.full((feature.shape[0], 3), 0.5, dtype=feature.dtype)
    have = torch.nonzero(owner >= 0).squeeze(1)
    if have.numel() == 0:
        return rgb
    blocks = Blocks(owner.index_select(0, have), networks, cfg.block)
    enc = torch.cat([feature.index_select(0, have), directions.index_select(0, have)], -1)
    c = F.relu(layer("colour_hidden", blocks.pack(enc), blocks))
    return rgb.index_put((have,), torch.sigmoid(blocks.unpack(layer("colour_out", c, blocks))))


class GridLookup:
    """Values of a 3D grid at points, ``border`` outside it. The grid is stored with a border
    of one cell, so clamping a point's cell into the stored grid is the whole inside test: a
    third of the work of indexing and testing each axis."""

    def __init__(self, grid: torch.Tensor, origin: torch.Tensor, size: float, border):
        padded = torch.full(tuple(n + 2 for n in grid.shape), border, dtype=grid.dtype)
        padded[1:-1, 1:-1, 1:-1] = grid
        self.values = padded.reshape(-1)
        self.origin, self.size = origin, size
        self.top = torch.tensor(padded.shape, dtype=torch.float32) - 1
        # Flat indices stay exact in float32: grids here hold far under 2^24 cells.
        self.strides = torch.tensor([padded.shape[1] * padded.shape[2], padded.shape[2], 1],
                                    dtype=torch.float32)

    def __call__(self, points: torch.Tensor) -> torch.Tensor:
        ijk = torch.floor((points - self.origin) / self.size).add_(1)
        ijk = torch.minimum(ijk.clamp_(min=0), self.top).nan_to_num_(0.0)  # NaN: the border
        return self.values.index_select(0, (ijk @ self.strides).long())


def _assign_networks(occupancy: torch.Tensor, per_cell: int) -> torch.Tensor:
    """Network index per cell: one for every cell the surface passes through (dilated by one
    voxel so samples just outside the surface find a network), EMPTY or SOLID elsewhere."""
    occ = occupancy.float()[None, None]
    free = 1.0 - occ
    near_free = F.max_pool3d(free, 3, stride=1, padding=1) > 0
    near_occ = F.max_pool3d(occ, 3, stride=1, padding=1) > 0
    surface = (near_free & near_occ)[0, 0]
    cells = [s // per_cell for s in occupancy.shape]

    def by_cell(v: torch.Tensor) -> torch.Tensor:
        return v.reshape(cells[0], per_cell, cells[1], per_cell, cells[2], per_cell).permute(
            0, 2, 4, 1, 3, 5).reshape(*cells, -1)

    has_surface = by_cell(surface).any(-1)
    all_occ = by_cell(occupancy).all(-1)
    net = torch.full(cells, EMPTY, dtype=torch.long)
    net[all_occ] = SOLID
    idx = torch.nonzero(has_surface.reshape(-1)).squeeze(1)
    net.reshape(-1)[idx] = torch.arange(idx.numel())
    return net
