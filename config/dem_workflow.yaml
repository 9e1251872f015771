# `lbdem pack --config` of the default workflow (config/config.yaml, pack: config:).
# Keys as in config/dem_default.yaml (which holds every default), SI units; only the
# differences from the defaults are given here.
# The default workflow case, sphere-bed-A, is a bed of glass spheres (d = 2 mm in a
# 10 mm cylinder): its grain library (`lbdem grains --exclude-border`, 300 nodes per
# grain: 75 level-set grains) packs to rest in ~2.5 min (plug) on one thread; see
# benchmarks/results/dem.md.  For a sand stack, set the density back to 2650 (quartz).
density: 2500.0              # kg/m^3, glass (library.h5 stores no density)
