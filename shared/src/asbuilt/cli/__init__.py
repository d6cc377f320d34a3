"""The `asbuilt` command line."""
