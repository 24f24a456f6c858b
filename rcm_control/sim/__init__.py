"""Kinematic simulator of paper Section V-A: plant, oracle tracker, protocol, batched runner, report."""
