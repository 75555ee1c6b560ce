"""Closed-loop simulation: configuration, scene, sensing, plants, the multi-rate simulator."""
