"""Environment factories for the paper's tasks and the quirks needed to match D4RL."""
