"""The framework's release (semantic versioning: ``CHANGELOG.md``)."""

__version__ = "0.2.0"
