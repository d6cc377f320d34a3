"""Synthetic construction-site generator: procedural washroom interiors with MEP networks as a 3DGS splat,
a laser cloud, anchor pairs and exact ground truth."""

from .gtformat import decode_ids, encode_ids, read_gt
from .site import CATEGORIES, Site, generate_site
from .writer import write_site

__all__ = ["CATEGORIES", "Site", "decode_ids", "encode_ids", "generate_site", "read_gt", "write_site"]
