"""The segmenter service of asbuilt."""
