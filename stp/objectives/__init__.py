"""Training targets, kept apart from the networks they train."""
