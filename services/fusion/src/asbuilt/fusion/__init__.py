"""The fusion service of asbuilt."""
