"""Tactile-only 6-DoF pose tracking of a known object (see docs/pose.md)."""
