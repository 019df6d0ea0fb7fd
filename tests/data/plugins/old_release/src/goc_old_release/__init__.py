"""A plugin built for goc-framework 0.1 (test fixture): importing it is a test failure."""

raise RuntimeError("goc_old_release was imported although it does not support this release")
