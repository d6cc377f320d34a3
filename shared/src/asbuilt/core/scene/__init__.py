"""Scene data: 3DGS splats and point clouds, their readers, writers and cheap header probes."""

from .anchors import parse_anchors, read_anchors
from .cloud import CLOUD_SUFFIXES, PointCloud, read_cloud
from .probe import probe_cloud, probe_splat
from .splat import SH_C0, Splat, read_splat, write_splat
from .writers import las_class_codes, read_labelled_ply, write_labelled_ply, write_las

__all__ = [
    "SH_C0", "Splat", "read_splat", "write_splat",
    "CLOUD_SUFFIXES", "PointCloud", "read_cloud",
    "probe_splat", "probe_cloud",
    "write_labelled_ply", "read_labelled_ply", "write_las", "las_class_codes",
    "parse_anchors", "read_anchors",
]
