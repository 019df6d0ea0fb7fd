"""The small interfaces between the parts: worlds, perception sources, planners, events."""
