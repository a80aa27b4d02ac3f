"""Dataset generators for tasks whose data cannot be downloaded here."""
