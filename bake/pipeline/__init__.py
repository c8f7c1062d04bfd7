"""Configs, the planner, and the cached product graph: config -> plan -> graph -> files."""
