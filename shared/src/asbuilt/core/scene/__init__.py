"""Scene data: 3DGS splats and point clouds, their readers, writers and cheap header probes."""

from .splat import SH_C0, Splat, read_splat, write_splat

__all__ = ["SH_C0", "Splat", "read_splat", "write_splat"]
