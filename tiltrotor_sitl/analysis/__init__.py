"""Offline analysis: tracking metrics, the colour-map checks, figures, logged-flight analysis."""
