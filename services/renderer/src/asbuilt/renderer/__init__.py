"""The renderer service of asbuilt."""
