"""The orchestrator service of asbuilt."""
