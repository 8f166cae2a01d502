"""The paper's 18 YCB objects (appendix section 8) as simulator bodies.

No YCB meshes ship with this machine, so each object has a proxy: primitives sized to the real
object's outer dimensions and mass, coloured after its packaging, with visual-only label bands and
patches so that appearance, not just silhouette, tells objects apart. Where a YCB folder is given
(``<root>/<name>/google_16k/textured.obj``) the scanned mesh is used instead.

Every object frame has its origin at the centre of the object's axis-aligned bounding box, z up
as the object stands; ``bbox_min``/``bbox_max`` are that box (metres), the same box KiloOSF's
occupancy grid covers and the planner reads.

Dimensions and masses are from the YCB object table (Calli et al., "Benchmarking in Manipulation
Research Using the Yale-CMU-Berkeley Object and Model Set", IEEE RAM 2015, Table 1), unless an
entry's ``source`` says it is our estimate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

YCB_TABLE = "YCB table (Calli et al. 2015, Table 1)"


@dataclass(frozen=True)
class Part:
    """One primitive of a proxy, in the object frame.

    ``size``: box half extents (3), cylinder (radius, length), sphere (radius,). Visual-only parts
    (labels, lids) stand proud of the surface by under a millimetre and take no part in contact.
    """

    kind: str
    size: tuple[float, ...]
    position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    quaternion: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)
    rgba: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    collision: bool = True

    def corners(self) -> np.ndarray:
        """Points whose bounding box is the part's bounding box in the object frame."""
        if self.kind == "box":
            hx, hy, hz = self.size
            local = np.array([[sx * hx, sy * hy, sz * hz] for sx in (-1, 1) for sy in (-1, 1)
                              for sz in (-1, 1)])
        elif self.kind == "cylinder":
            r, length = self.size
            ang = np.linspace(0, 2 * np.pi, 73)
            ring = np.stack([r * np.cos(ang), r * np.sin(ang)], axis=1)
            local = np.concatenate([np.c_[ring, np.full(len(ring), z)]
                                    for z in (-length / 2, length / 2)])
        elif self.kind == "sphere":
            (r,) = self.size
            local = np.array([[sx * r, sy * r, sz * r] for sx in (-1, 1) for sy in (-1, 1)
                              for sz in (-1, 1)])
            return local + np.asarray(self.position)  # a sphere's box does not rotate
        else:
            raise ValueError(f"unknown part kind {self.kind!r}")
        return Rotation.from_quat(self.quaternion).apply(local) + np.asarray(self.position)


@dataclass(frozen=True)
class ObjectSpec:
    """A catalogue entry: what the simulator builds and what the models are told about it."""

    name: str
    dimensions: tuple[float, float, float]   # outer x, y, z extent, metres
    mass: float                               # kg
    source: str                               # where dimensions and mass come from
    parts: tuple[Part, ...] = field(default_factory=tuple)
    mesh_file: str | None = None              # a YCB textured.obj used instead of the parts

    @property
    def bbox_min(self) -> np.ndarray:
        return -np.asarray(self.dimensions) / 2

    @property
    def bbox_max(self) -> np.ndarray:
        return np.asarray(self.dimensions) / 2


# --- proxy builders ----------------------------------------------------------------------------

PROUD = 0.0007  # how far a visual label stands off the surface, metres


def _rgba(hex_colour: str) -> tuple[float, float, float, float]:
    h = hex_colour.lstrip("#")
    return (int(h[0:2], 16) / 255, int(h[2:4], 16) / 255, int(h[4:6], 16) / 255, 1.0)


def _yaw(deg: float) -> tuple[float, float, float, float]:
    return tuple(Rotation.from_euler("z", deg, degrees=True).as_quat())


def _box_product(dims, body: str, band: str, patch: str) -> tuple[Part, ...]:
    """A printed box: body, a band around the middle, a logo patch on the large faces."""
    hx, hy, hz = (d / 2 for d in dims)
    big_x = dims[0] < dims[1]  # the large faces are normal to the thinner axis
    if big_x:
        patch_size = (hx + PROUD, 0.35 * hy, 0.18 * hz)
    else:
        patch_size = (0.35 * hx, hy + PROUD, 0.18 * hz)
    return (Part("box", (hx, hy, hz), rgba=_rgba(body)),
            Part("box", (hx + PROUD, hy + PROUD, 0.22 * hz), (0, 0, -0.25 * hz), rgba=_rgba(band),
                 collision=False),
            Part("box", patch_size, (0, 0, 0.45 * hz), rgba=_rgba(patch), collision=False))


def _can(diameter, height, body: str, label: str, lid: str) -> tuple[Part, ...]:
    r, h = diameter / 2, height
    return (Part("cylinder", (r, h), rgba=_rgba(body)),
            Part("cylinder", (r + PROUD, 0.55 * h), (0, 0, -0.05 * h), rgba=_rgba(label),
                 collision=False),
            Part("cylinder", (0.85 * r, 2 * PROUD), (0, 0, h / 2), rgba=_rgba(lid),
                 collision=False))


def _bottle(dims, body_height, cap_radius, body: str, label: str, cap: str,
            cap_offset=(0.0, 0.0)) -> tuple[Part, ...]:
    """A bottle: a box body up to ``body_height``, a cylindrical neck and cap above it."""
    hx, hy, hz = (d / 2 for d in dims)
    cap_len = dims[2] - body_height
    bh = body_height / 2
    return (Part("box", (hx, hy, bh), (0, 0, -hz + bh), rgba=_rgba(body)),
            Part("cylinder", (cap_radius, cap_len), (*cap_offset, hz - cap_len / 2),
                 rgba=_rgba(cap)),
            Part("box", (hx + PROUD, 0.8 * hy, 0.3 * bh), (0, 0, -hz + bh), rgba=_rgba(label),
                 collision=False))


def _dish(diameter, height, base_radius, thickness, segments, colour: str,
          inner: str) -> tuple[Part, ...]:
    """Bowl or plate: a base disc and a ring of tilted wall segments out to the rim."""
    r_top, hz = diameter / 2, height / 2
    base_h = thickness
    parts = [Part("cylinder", (base_radius, base_h), (0, 0, -hz + base_h / 2), rgba=_rgba(inner))]
    run, rise = r_top - base_radius, height - base_h
    slant = math.hypot(run, rise)
    tilt = math.atan2(rise, run)  # wall angle above the horizontal
    width = 2 * math.pi * (base_radius + r_top) / 2 / segments * 1.15
    # Each slab lies along the slant line from the base's edge to the rim; _fit then scales the
    # whole layout onto the exact outer dimensions.
    for i in range(segments):
        a = 2 * math.pi * i / segments
        rot = Rotation.from_euler("ZY", [a, -tilt])
        centre_r = base_radius + run / 2
        centre_z = -hz + base_h + rise / 2
        parts.append(Part("box", (slant / 2, width / 2, thickness / 2),
                          (centre_r * math.cos(a), centre_r * math.sin(a), centre_z),
                          tuple(rot.as_quat()), rgba=_rgba(colour)))
    return tuple(parts)


def _fit(spec_parts: tuple[Part, ...], dims) -> tuple[Part, ...]:
    """Scale and centre the collision layout so its bounding box is exactly ``dims``."""
    pts = np.concatenate([p.corners() for p in spec_parts if p.collision])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    centre, scale = (lo + hi) / 2, np.asarray(dims) / (hi - lo)
    out = []
    for p in spec_parts:
        pos = (np.asarray(p.position) - centre) * scale
        if p.kind == "box":
            # Axis-aligned boxes scale per axis; rotated ones only uniformly in the plane.
            s = scale if np.allclose(p.quaternion, (0, 0, 0, 1)) else np.full(3, scale.mean())
            size = tuple(np.asarray(p.size) * s)
        elif p.kind == "cylinder":
            size = (p.size[0] * scale[:2].mean(), p.size[1] * scale[2])
        else:
            size = (p.size[0] * scale.mean(),)
        out.append(Part(p.kind, tuple(float(v) for v in size), tuple(float(v) for v in pos),
                        p.quaternion, p.rgba, p.collision))
    return tuple(out)


def _banana(dims) -> tuple[Part, ...]:
    length, width, height = dims
    r = height / 2
    n = 7
    sag = width - 2 * r  # how far the arc bows out, so the footprint is ``width`` wide
    xs = np.linspace(-length / 2 + r, length / 2 - r, n)
    half = xs[-1]
    ys = sag * (1 - (xs / half) ** 2) - sag / 2
    parts = []
    for i in range(n - 1):
        a, b = np.array([xs[i], ys[i]]), np.array([xs[i + 1], ys[i + 1]])
        mid, d = (a + b) / 2, b - a
        quat = Rotation.from_euler("ZY", [math.atan2(d[1], d[0]), 90], degrees=True).as_quat()
        parts.append(Part("cylinder", (r, float(np.linalg.norm(d))), (mid[0], mid[1], 0.0),
                          tuple(quat), _rgba("#f2d23c")))
        parts.append(Part("sphere", (r,), (xs[i + 1], ys[i + 1], 0.0), rgba=_rgba("#f2d23c")))
    parts.append(Part("sphere", (r,), (xs[0], ys[0], 0.0), rgba=_rgba("#f2d23c")))
    parts += [Part("sphere", (r * 0.6,), (x, y, 0.0), rgba=_rgba("#5a3d1e"), collision=False)
              for x, y in ((xs[0] - 0.45 * r, ys[0]), (xs[-1] + 0.45 * r, ys[-1]))]
    return tuple(parts)


def _pitcher(dims) -> tuple[Part, ...]:
    width, depth, height = dims
    r = depth / 2
    handle_w = width - depth
    return (Part("cylinder", (r, height), (-handle_w / 2, 0, 0), rgba=_rgba("#2f6fb5")),
            Part("box", (handle_w / 2, 0.012, 0.32 * height), (width / 2 - handle_w / 2, 0, 0.05),
                 rgba=_rgba("#2f6fb5")),
            Part("cylinder", (r + PROUD, 0.08 * height), (-handle_w / 2, 0, 0.38 * height),
                 rgba=_rgba("#e8eef5"), collision=False))


def _peg_board(dims) -> tuple[Part, ...]:
    hx, hy, hz = (d / 2 for d in dims)
    parts = [Part("box", (hx, hy, hz), rgba=_rgba("#d9d9d4"))]
    for i in range(3):
        for j in range(3):
            parts.append(Part("cylinder", (0.006, 2 * PROUD),
                              (-0.035 + 0.025 * i, -0.025 + 0.025 * j, hz),
                              rgba=_rgba("#303030"), collision=False))
    parts.append(Part("box", (0.012, hy * 0.8, PROUD), (hx - 0.02, 0, hz), rgba=_rgba("#c23b22"),
                      collision=False))
    return tuple(parts)


def _airplane_body(dims) -> tuple[Part, ...]:
    length, span, height = dims
    return (Part("box", (length / 2, 0.022, height / 2), rgba=_rgba("#d8312b")),
            Part("box", (0.03, span / 2, 0.008), (0.02, 0, -height / 2 + 0.008),
                 rgba=_rgba("#2a62c9")),
            Part("box", (0.012, span / 2 + PROUD, 0.008 + PROUD), (0.02, 0, -height / 2 + 0.008),
                 rgba=_rgba("#f3c623"), collision=False))


def _duplo(dims) -> tuple[Part, ...]:
    length, width, height = dims
    stud_h, stud_r = 0.0045, 0.0048
    body_h = height - stud_h
    parts = [Part("box", (length / 2, width / 2, body_h / 2), (0, 0, -height / 2 + body_h / 2),
                  rgba=_rgba("#2e9e44"))]
    for i in range(4):
        for j in range(2):
            parts.append(Part("cylinder", (stud_r, stud_h),
                              (-0.024 + 0.016 * i, -0.008 + 0.016 * j, height / 2 - stud_h / 2),
                              rgba=_rgba("#35b04d")))
    return tuple(parts)


def _wood_block(dims) -> tuple[Part, ...]:
    hx, hy, hz = (d / 2 for d in dims)
    parts = [Part("box", (hx, hy, hz), rgba=_rgba("#c8a26b"))]
    for z in (-0.6, -0.15, 0.35, 0.75):
        parts.append(Part("box", (hx + PROUD, hy + PROUD, 0.025 * hz), (0, 0, z * hz),
                          rgba=_rgba("#9c7440"), collision=False))
    return tuple(parts)


def _spec(name, dims, mass, parts, source=YCB_TABLE) -> ObjectSpec:
    dims = tuple(float(d) for d in dims)
    for _ in range(3):  # tilted slabs scale only approximately; a few passes converge
        parts = _fit(parts, dims)
    return ObjectSpec(name, dims, float(mass), source, parts)


def _build_catalogue() -> dict[str, ObjectSpec]:
    cat = [
        _spec("002_master_chef_can", (0.102, 0.102, 0.139), 0.414,
              _can(0.102, 0.139, "#1d4f91", "#f0e6d2", "#b8b8b8")),
        _spec("003_cracker_box", (0.060, 0.158, 0.210), 0.411,
              _box_product((0.060, 0.158, 0.210), "#c9261c", "#f5d33f", "#ffffff")),
        _spec("004_sugar_box", (0.038, 0.089, 0.175), 0.514,
              _box_product((0.038, 0.089, 0.175), "#f2e14c", "#ffffff", "#1f55a8")),
        _spec("006_mustard_bottle", (0.050, 0.085, 0.175), 0.603,
              _bottle((0.050, 0.085, 0.175), 0.140, 0.014, "#f5c400", "#2b57b4", "#d7261e")),
        _spec("007_tuna_fish_can", (0.085, 0.085, 0.033), 0.171,
              _can(0.085, 0.033, "#c9ccd1", "#2552a3", "#e2c044")),
        _spec("008_pudding_box", (0.035, 0.110, 0.089), 0.187,
              _box_product((0.035, 0.110, 0.089), "#6b3e22", "#2d6cc0", "#f4efe6")),
        _spec("009_gelatin_box", (0.028, 0.085, 0.073), 0.097,
              _box_product((0.028, 0.085, 0.073), "#d6203a", "#ffffff", "#1c3f94")),
        _spec("010_potted_meat_can", (0.050, 0.097, 0.082), 0.370,
              _box_product((0.050, 0.097, 0.082), "#27458f", "#f2c230", "#bfc3c8")),
        _spec("011_banana", (0.190, 0.066, 0.036), 0.066, _banana((0.190, 0.066, 0.036)),
              source=YCB_TABLE + " for length 190 mm and thickness 36 mm; the 66 mm width of "
              "the curved footprint is our estimate"),
        _spec("019_pitcher_base", (0.108, 0.090, 0.235), 0.178, _pitcher((0.108, 0.090, 0.235)),
              source=YCB_TABLE + " for 108 mm across (handle included) and 235 mm height; "
              "the 90 mm body diameter is our estimate"),
        _spec("021_bleach_cleanser", (0.065, 0.098, 0.250), 1.131,
              _bottle((0.065, 0.098, 0.250), 0.190, 0.018, "#f4f4f0", "#1c66c4", "#e03a2f")),
        _spec("022_windex_bottle", (0.080, 0.105, 0.270), 1.022,
              _bottle((0.080, 0.105, 0.270), 0.200, 0.020, "#3aa0e0", "#ffffff", "#f4f4f4",
                      cap_offset=(0.0, 0.015))),
        _spec("024_bowl", (0.159, 0.159, 0.053), 0.147,
              _dish(0.159, 0.053, 0.040, 0.006, 14, "#d33a2c", "#b52f23")),
        _spec("029_plate", (0.258, 0.258, 0.024), 0.279,
              _dish(0.258, 0.024, 0.090, 0.006, 14, "#d8473a", "#e8e2d8")),
        _spec("036_wood_block", (0.085, 0.085, 0.200), 0.729, _wood_block((0.085, 0.085, 0.200))),
        _spec("071_nine_hole_peg_test", (0.115, 0.120, 0.025), 1.435,
              _peg_board((0.115, 0.120, 0.025)),
              source=YCB_TABLE + " for footprint and mass (its 1150 x 1200 x 1200 entry is read "
              "as 115 x 120 mm); the 25 mm board height is our estimate"),
        _spec("072a_toy_airplane", (0.180, 0.110, 0.050), 0.120,
              _airplane_body((0.180, 0.110, 0.050)),
              source="our estimate of the fuselage part (a) of the YCB toy airplane: the YCB "
              "table gives only the assembled plane, 171 x 266 x 280 mm, 570 g"),
        _spec("073g_lego_duplo", (0.0635, 0.0318, 0.0237), 0.012, _duplo((0.0635, 0.0318, 0.0237)),
              source="a standard 2x4 Duplo brick (63.5 x 31.8 mm, 19.2 mm + 4.5 mm studs); "
              "the YCB table lists the Duplo set only as a whole"),
    ]
    return {spec.name: spec for spec in cat}


CATALOGUE: dict[str, ObjectSpec] = _build_catalogue()
OBJECT_NAMES: tuple[str, ...] = tuple(CATALOGUE)


def obj_vertex_bounds(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Bounding box of the vertices of a Wavefront OBJ file."""
    verts = [list(map(float, line.split()[1:4])) for line in path.read_text().splitlines()
             if line.startswith("v ")]
    if not verts:
        raise ValueError(f"{path} has no vertices")
    pts = np.asarray(verts)
    return pts.min(axis=0), pts.max(axis=0)


def object_spec(name: str, ycb_root: str | Path | None = None) -> ObjectSpec:
    """The catalogue entry for ``name``, using the scanned YCB mesh when ``ycb_root`` has it."""
    if name not in CATALOGUE:
        raise KeyError(f"unknown object {name!r}; the catalogue has {', '.join(OBJECT_NAMES)}")
    spec = CATALOGUE[name]
    if ycb_root:
        mesh = Path(ycb_root) / name / "google_16k" / "textured.obj"
        if mesh.is_file():
            lo, hi = obj_vertex_bounds(mesh)
            return ObjectSpec(name, tuple(float(v) for v in hi - lo), spec.mass,
                              f"YCB scan {mesh}", (), str(mesh))
    return spec
