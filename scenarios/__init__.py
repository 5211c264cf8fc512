"""Scenario data (TOML robots, scenes and meshes), installed with the package so scenarios
load by name. Format: README.md in this folder."""
