"""Segmenter backends: `classical` (embedded default, no weights) and `sam` (segment-anything checkpoint)."""
