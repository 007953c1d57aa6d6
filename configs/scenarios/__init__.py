"""Scenario files for `wmr sim` (a data package)."""
