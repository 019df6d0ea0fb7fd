# viz=none: no visualiser (the default); viz=rerun writes run.rrd (plugins/goc_rerun, docs/viz.md)
name: none
