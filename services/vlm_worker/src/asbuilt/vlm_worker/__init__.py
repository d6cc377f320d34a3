"""The vlm_worker service of asbuilt."""
