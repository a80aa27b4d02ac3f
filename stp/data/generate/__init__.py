"""Dataset generators: D4RL's collection recipes, run locally to make the data."""
