"""The three networks STP trains: shortcut planner (DiT), critic, inverse dynamics."""
