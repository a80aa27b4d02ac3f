"""Rollouts, scores and pictures of a trained planner."""
