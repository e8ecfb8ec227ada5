"""vibeact."""
