"""Shipped YAML configurations (data only)."""
