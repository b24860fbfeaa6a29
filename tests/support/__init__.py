"""Test helpers shared by the hardening tests (issue 5): a lossy UDP proxy and MAVLink fuzz generators."""
