"""Navigation agents that consume (predicted) depth."""
