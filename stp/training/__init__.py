"""One training stage for the shortcut planner, critic and inverse dynamics."""
