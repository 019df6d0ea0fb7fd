"""Slot-wide conformance suites: every installed backend of a slot against known answers."""
