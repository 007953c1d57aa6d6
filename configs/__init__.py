"""Configuration files shipped with wmr-runtime (a data package: importlib.resources finds them)."""
