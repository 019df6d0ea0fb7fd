"""A plugin of goc-framework 0.1.0 (test fixture)."""
