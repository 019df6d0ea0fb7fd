"""The task model (paper Sec. III-B): graphs of constraints, constraints, task files, scenes."""
