"""The reasoner service of asbuilt."""
