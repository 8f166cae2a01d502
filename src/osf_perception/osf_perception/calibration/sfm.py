"""Relative camera poses by COLMAP (pycolmap): SIFT features, exhaustive matching, incremental
mapping over an image folder (appendix section 6).

The result is in COLMAP's own frame and scale; ``align`` makes it metric in the table frame.
With known intrinsics (one pinhole camera model for every image) COLMAP keeps them fixed;
without, it estimates one shared camera and reports it.
"""

from __future__ import annotations

import logging
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from osf_interfaces.arrays import Intrinsics

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp")


class SfMError(RuntimeError):
    """The reconstruction failed or registered too few images; the text says how many."""


@dataclass
class Reconstruction:
    world_from_camera: dict[str, np.ndarray]   # image file name -> [x, y, z, qx, qy, qz, qw]
    intrinsics: Intrinsics                     # the camera COLMAP used (fixed or estimated)
    images: int                                # images in the folder
    points: int                                # triangulated 3-D points
    reprojection_px: float                     # COLMAP's mean reprojection error


def image_files(folder: Path) -> list[Path]:
    return sorted(p for p in Path(folder).iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)


def reconstruct(folder: str | Path, intrinsics: Intrinsics | None = None,
                min_registered: int = 3, threads: int = 2, seed: int = 0,
                work_dir: str | Path | None = None) -> Reconstruction:
    """Run COLMAP on every image of ``folder``; SfMError if fewer than ``min_registered``
    images register in its largest model."""
    import pycolmap

    folder = Path(folder)
    files = image_files(folder)
    if len(files) < min_registered:
        raise SfMError(f"{folder} holds {len(files)} images; COLMAP needs at least "
                       f"{min_registered}")
    with tempfile.TemporaryDirectory(prefix="osf-colmap-", dir=work_dir) as tmp:
        db = Path(tmp) / "database.db"
        reader = pycolmap.ImageReaderOptions()
        reader.camera_model = "PINHOLE"
        if intrinsics is not None:
            k = intrinsics.k
            reader.camera_params = f"{k[0, 0]},{k[1, 1]},{k[0, 2]},{k[1, 2]}"
        extraction = pycolmap.FeatureExtractionOptions()
        extraction.num_threads = threads
        extraction.use_gpu = False
        pycolmap.extract_features(db, folder, image_names=[f.name for f in files],
                                  camera_mode=pycolmap.CameraMode.SINGLE,
                                  reader_options=reader, extraction_options=extraction,
                                  device=pycolmap.Device.cpu)
        pycolmap.match_exhaustive(db, device=pycolmap.Device.cpu)
        options = pycolmap.IncrementalPipelineOptions()
        options.num_threads = threads
        options.random_seed = seed
        if intrinsics is not None:
            options.ba_refine_focal_length = False
            options.ba_refine_principal_point = False
            options.ba_refine_extra_params = False
        models = pycolmap.incremental_mapping(db, folder, Path(tmp), options=options)
    if not models:
        raise SfMError(f"COLMAP registered none of the {len(files)} images in {folder} "
                       "(too little texture or overlap between the views)")
    model = max(models.values(), key=lambda m: m.num_reg_images())
    if model.num_reg_images() < min_registered:
        raise SfMError(f"COLMAP registered {model.num_reg_images()} of the {len(files)} images "
                       f"in {folder}; at least {min_registered} are needed")
    poses = {}
    for image in model.images.values():
        if not image.has_pose:
            continue
        cam_from_world = image.cam_from_world()
        m = cam_from_world.matrix()
        r = Rotation.from_matrix(m[:, :3])
        poses[image.name] = np.concatenate([-(r.inv().apply(m[:, 3])), r.inv().as_quat()])
    camera = next(iter(model.cameras.values()))
    fx, fy, cx, cy = camera.params[:4]
    k = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    logging.getLogger(__name__).info("COLMAP registered %d of %d images", len(poses), len(files))
    return Reconstruction(poses, Intrinsics(camera.width, camera.height, k, np.zeros(5)),
                          len(files), model.num_points3D(),
                          float(model.compute_mean_reprojection_error()))
