"""Conversational-group detection from a gate function, and its metric."""
