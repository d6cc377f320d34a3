"""Plane fitting on a real terrestrial laser scan (pumpA) agrees with Open3D's RANSAC on the floor."""

from __future__ import annotations

import numpy as np
import pytest

from asbuilt.core.testing import DATA_DIR
from asbuilt.reasoner.primitives import fit_plane

SCAN = DATA_DIR / "pye57_pumpA" / "pumpAVisualReferenceImage.e57"


def test_floor_of_the_pump_room_matches_open3d():
    if not SCAN.exists():
        pytest.skip(f"real capture not present at {SCAN}")
    pye57 = pytest.importorskip("pye57")
    o3d = pytest.importorskip("open3d")
    scan = pye57.E57(str(SCAN)).read_scan(0, ignore_missing_fields=True)
    pts = np.column_stack([scan["cartesianX"], scan["cartesianY"], scan["cartesianZ"]])
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts)).voxel_down_sample(0.03)
    sample = np.asarray(cloud.points)
    model, inliers = cloud.segment_plane(distance_threshold=0.02, ransac_n=3, num_iterations=2000)
    ref_n = np.asarray(model[:3]) / np.linalg.norm(model[:3])
    ref_offset = -model[3] / np.linalg.norm(model[:3])
    ours = fit_plane(sample, inlier_m=0.02, iterations=512)
    sign = np.sign(ours.normal @ ref_n)
    angle = np.degrees(np.arccos(np.clip(abs(ours.normal @ ref_n), 0, 1)))
    assert angle < 0.5
    assert abs(ours.offset - sign * ref_offset) < 0.01
    assert ours.normal[2] > 0.99
    assert ours.inlier_ratio == pytest.approx(len(inliers) / len(sample), abs=0.03)
    assert ours.rmse < 0.012
