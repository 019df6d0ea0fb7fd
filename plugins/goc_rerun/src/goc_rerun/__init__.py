"""Rerun recordings of goc-framework runs (``viz=rerun``) and ``goc view``."""
