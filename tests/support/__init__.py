"""Test helpers shared by the hardening tests: a lossy UDP proxy and MAVLink fuzz generators."""
