"""Kinematic simulator of paper Section V-A: plant, oracle tracker, protocol and benchmark."""
