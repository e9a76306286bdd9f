"""Thin command-line front ends over the runecal API (one module per command)."""
