"""File plumbing shared by every layer: atomic writes, the directory lock, safe paths."""
