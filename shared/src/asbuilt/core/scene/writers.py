"""Labelled point cloud writers: `labelled.ply` (instance + label per point) and LAS/LAZ with classification."""

from __future__ import annotations

import json
import os

import numpy as np

from asbuilt.core.errors import DataError, InputError

from . import _ply
from ._atomic import atomic_path, write_bytes_atomic
from .cloud import PointCloud

LABELS_COMMENT = "asbuilt_labels "
"""Prefix of the PLY comment line holding the JSON list of label names of labelled.ply."""

ASPRS_CODES: dict[str, int] = {
    "unclassified": 1, "ground": 2, "low_vegetation": 3, "medium_vegetation": 4, "high_vegetation": 5,
    "vegetation": 5, "tree": 5, "building": 6, "noise": 7, "water": 9, "rail": 10, "road": 11,
    "wire": 14, "cable": 14, "tower": 15, "bridge": 17,
}
"""Label names with a natural ASPRS LAS 1.4 class; every other label gets a user code from USER_CODE_START."""

USER_CODE_START = 64
LAS_UNLABELLED = 1
LAS_VLR_USER_ID = "asbuilt"
LAS_VLR_RECORD_ID = 1


def _check_labels(cloud: PointCloud, label: np.ndarray, labels: list[str], instance: np.ndarray | None):
    n = len(cloud)
    label = np.asarray(label)
    if label.shape != (n,) or label.dtype.kind not in "iu":
        raise InputError(f"label must be an integer array of shape ({n},), got {label.dtype} {label.shape}")
    if label.size and (label.min() < -1 or label.max() >= len(labels)):
        raise InputError(f"label values must lie in -1..{len(labels) - 1}, got {label.min()}..{label.max()}")
    if instance is not None:
        instance = np.asarray(instance)
        if instance.shape != (n,) or instance.dtype.kind not in "iu":
            raise InputError(f"instance must be an integer array of shape ({n},), got {instance.dtype} "
                             f"{instance.shape}")
        if instance.size and instance.min() < -1:
            raise InputError("instance ids must be >= -1")
    return label.astype(np.int32), None if instance is None else instance.astype(np.int32)


def write_labelled_ply(path: str | os.PathLike, cloud: PointCloud, instance: np.ndarray, label: np.ndarray,
                       labels: list[str]) -> None:
    """Write every point of `cloud` in input order as binary PLY: double x y z, uchar red green blue (when the
    cloud has colour), int instance (-1 none), int label (index into `labels`, -1 none); the label names go
    in a comment line `asbuilt_labels <JSON list>`. Atomic."""
    label, instance = _check_labels(cloud, label, labels, instance)
    if instance is None:
        raise InputError("instance array is required")
    fields = [("x", "<f8"), ("y", "<f8"), ("z", "<f8")]
    if cloud.rgb is not None:
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    fields += [("instance", "<i4"), ("label", "<i4")]
    out = np.empty(len(cloud), dtype=fields)
    for i, c in enumerate("xyz"):
        out[c] = cloud.xyz[:, i]
    if cloud.rgb is not None:
        for i, c in enumerate(("red", "green", "blue")):
            out[c] = cloud.rgb[:, i]
    out["instance"] = instance
    out["label"] = label
    head, body = _ply.ply_bytes(out, [LABELS_COMMENT + json.dumps(list(labels))])
    write_bytes_atomic(path, head, body)


def read_labelled_ply(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[str]]:
    """Read a labelled.ply back: xyz (N, 3) float64, instance (N,) int32, label (N,) int32, label names."""
    header = _ply.read_header(path)
    v = _ply.read_element(path, header, "vertex")
    for name in ("x", "y", "z", "instance", "label"):
        if name not in v.dtype.names:
            raise DataError(path, f"labelled PLY lacks property {name}")
    names = next((json.loads(c[len(LABELS_COMMENT):]) for c in header.comments if c.startswith(LABELS_COMMENT)),
                 None)
    if names is None:
        raise DataError(path, "labelled PLY has no asbuilt_labels comment")
    xyz = np.stack([v[c].astype(np.float64) for c in "xyz"], axis=1)
    return xyz, v["instance"].astype(np.int32), v["label"].astype(np.int32), names


def las_class_codes(labels: list[str]) -> dict[str, int]:
    """Label name -> LAS classification code: ASPRS where natural, else user codes from 64 upward."""
    codes: dict[str, int] = {}
    nxt = USER_CODE_START
    for name in labels:
        key = name.strip().lower().replace(" ", "_")
        if key in ASPRS_CODES:
            codes[name] = ASPRS_CODES[key]
        else:
            if nxt > 255:
                raise InputError(f"too many labels for LAS classification codes (at most {255 - USER_CODE_START + 1} "
                                 "without an ASPRS class)")
            codes[name] = nxt
            nxt += 1
    return codes


def write_las(path: str | os.PathLike, cloud: PointCloud, label: np.ndarray, labels: list[str], *,
              instance: np.ndarray | None = None) -> dict[str, int]:
    """Write every point of `cloud` in input order as LAS 1.4 (LAZ when the name ends in .laz), point format 7
    with colour or 6 without; `classification` from `las_class_codes(labels)` (1 = unlabelled), the mapping as
    JSON in a VLR (user id 'asbuilt', record 1), an int32 extra dimension `instance` when given; points
    without a valid position are written at the header offset with the withheld flag. Atomic.
    Returns the label -> code mapping."""
    import laspy

    label, instance = _check_labels(cloud, label, labels, instance)
    codes = las_class_codes(labels)
    fmt = 7 if cloud.rgb is not None else 6
    header = laspy.LasHeader(point_format=fmt, version="1.4")
    good = cloud.valid
    lo = np.floor(cloud.xyz[good].min(axis=0))
    hi = cloud.xyz[good].max(axis=0)
    scale = 1e-4 if float((hi - lo).max()) < 2.0e5 else 1e-3
    header.offsets = lo
    header.scales = np.array([scale] * 3)
    if instance is not None:
        header.add_extra_dim(laspy.ExtraBytesParams(name="instance", type=np.int32))
    mapping = {"labels": list(labels), "codes": codes, "unlabelled": LAS_UNLABELLED}
    header.vlrs.append(laspy.VLR(user_id=LAS_VLR_USER_ID, record_id=LAS_VLR_RECORD_ID,
                                 description="label name to class code", record_data=json.dumps(mapping).encode()))
    las = laspy.LasData(header)
    xyz = np.where(good[:, None], cloud.xyz, lo[None, :])
    las.x, las.y, las.z = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    lut = np.array([LAS_UNLABELLED] + [codes[name] for name in labels], dtype=np.uint8)
    las.classification = lut[label + 1]
    las.withheld = ~good
    if cloud.rgb is not None:
        rgb16 = cloud.rgb.astype(np.uint16) * 257
        las.red, las.green, las.blue = rgb16[:, 0], rgb16[:, 1], rgb16[:, 2]
    if cloud.intensity is not None:
        las.intensity = _intensity_u16(cloud.intensity)
    if instance is not None:
        las.instance = instance
    with atomic_path(path) as tmp:
        las.write(str(tmp))
    return codes


def _intensity_u16(intensity: np.ndarray) -> np.ndarray:
    v = np.nan_to_num(intensity.astype(np.float64))
    if v.size and v.max() <= 1.0 and v.min() >= 0.0:
        v = v * 65535.0
    return np.clip(v, 0, 65535).round().astype(np.uint16)


__all__ = ["write_labelled_ply", "read_labelled_ply", "write_las", "las_class_codes", "LABELS_COMMENT",
           "ASPRS_CODES", "USER_CODE_START"]
