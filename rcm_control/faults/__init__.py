"""The fault campaign: faults injected into the running node processes, and how they are scored."""
