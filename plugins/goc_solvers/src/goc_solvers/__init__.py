"""Built-in solver backends of goc-framework."""
