"""The gateway service of asbuilt."""
