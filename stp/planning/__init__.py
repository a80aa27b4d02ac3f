"""Turning a trained run into actions: shortcut sampling, scoring, action extraction."""
