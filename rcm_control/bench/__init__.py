"""Benchmarks: scripts that print measured figures (``rcm-bench-<what>``)."""
