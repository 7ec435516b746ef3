"""Scenarios built on the engine: the wall impact of model.md §5."""
