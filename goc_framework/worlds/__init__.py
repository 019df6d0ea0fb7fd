"""Pieces shared by the world plugins (they live in their own distributions)."""
