# The seed study's packing comparison (issue 10; benchmarks/seed_cases.py packing):
# sand grains (library from `lbdem synth --case sand-300`, 320 of its 373 whole grains,
# mean equivalent d 0.289 mm = 23 voxels of 12.5 um), 2650 kg/m^3, in water at 20 C,
# laterally periodic box 6 mean diameters wide: 1.7375 mm = 139 voxels of the scan (a
# periodic side must be a whole number of voxels for `lbdem voxelise`; the DEM needs
# 2 x (largest bounding diameter 0.823 mm + skin 0.032 mm) = 1.71 mm, lbdem/dem/broadphase.py);
# 320 grains make a bed ~8.3 d tall (280 made 7.3 d, session 7); groups of ten, the same settings for vacuum,
# fluid and plug: only --scene and --seed change.
#
# One setting differs from the engine defaults, to make the pour cheaper (measured in
# benchmarks/results/seed_cases.md, packing section, on 100-grain pours):
# - insertion.rest_speed 0.3 sqrt(g d) (default 0.1): the next group when every grain of
#   the last is slower than 16 mm/s (the rest test at 0.1, 5.3 mm/s, took 60-90 ms a group
#   in vacuum, 4-6x the 15 ms free fall from 1 d above the bed); a fixed cap of 30 ms
#   instead stacks the groups in mid-air in plug flow (grains settle at ~4 cm/s there:
#   "10 grains do not fit" after 3 groups), so the rest test stays, with a looser speed;
#   1.21x fewer steps, mean porosity +0.0024 (seed-to-seed 0.0021).
# The stiffness stays the engine default (3.03e6 Pa for this bed, dt 1.82 us): a tenth of
# it (dt 2.5x longer) left 100-grain beds denser by 0.015 (0.3818 +- 0.0015, two seeds,
# against 0.3965 +- 0.0055, three seeds), so it is not used.
density: 2650.0
container: {kind: box, size: [1.7375e-3, 1.7375e-3], periodic_lateral: true}
insertion: {mode: groups, group_size: 10, rest_speed: 0.3}
stop: {t_max: 20.0}
output: {interval: 0.05}
plug: {fluid_density: 998.2, viscosity: 1.002e-3, u_over_umf: 0.5}
# fluid (scene fluid; measured with benchmarks/fluid_pack_cost.py, benchmarks/results/seed_cases.md packing
# section): 12 voxels per mean equivalent d (dx 23.8 um, 73 x 73 laterally); tau 0.62 -> 13 DEM steps of 1.72 us
# per LB step (tau 0.619): lattice Mach 0.057 at the mean grain's settling speed (34.7 mm/s); a higher tau is cheaper
# but the grains' surface speed reached 0.0825 lattice units at tau 0.646 in the first group (the engine stops at
# 0.1); the drag does not depend on tau (one sphere of the mean d: settling speed within 0.12 % from tau 0.55 to 0.8);
# float32 populations (the same settling speed within 0.015 %, half the sweep's memory traffic).  Run with
# NUMBA_NUM_THREADS=2.  Predicted ~2.9 h on 2 idle cores for 320 grains (NOT the issue's 60 min; the DEM's
# 1.9 M steps are half of it): benchmarks/fluid_pack_cost.py --predict 13.
fluid: {density: 998.2, viscosity: 1.002e-3, voxels_per_diameter: 12.0, tau: 0.62, precision: float32}
