"""Coactive client core: no bpy."""
