"""Offline data: one episode container, readers and writers, windows for training."""
