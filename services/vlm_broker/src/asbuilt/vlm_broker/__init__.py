"""The vlm_broker service of asbuilt."""
