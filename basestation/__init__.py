"""Base station: one process per mission (central planning, clock, liveliness, recording)."""
