"""The localiser service of asbuilt."""
