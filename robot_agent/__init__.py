"""Robot agent: one process per robot (distributed CA-FMM, motion, RSS reports)."""
