"""trees package."""
