"""Common library of asbuilt: messages, codec, bus, settings, errors, logging, registry."""
