# The seed study's packing comparison (issue 10; benchmarks/seed_cases.py packing):
# sand grains (library from `lbdem synth --case sand-300`, 320 of its 373 whole grains,
# mean equivalent d 0.289 mm = 23 voxels of 12.5 um), 2650 kg/m^3, in water at 20 C,
# laterally periodic box 6 mean diameters wide: 1.7375 mm = 139 voxels of the scan (a
# periodic side must be a whole number of voxels for `lbdem voxelise`; the DEM needs
# 2 x (largest bounding diameter 0.823 mm + skin 0.032 mm) = 1.71 mm, lbdem/dem/broadphase.py);
# 320 grains make a bed ~8.3 d tall (280 made 7.3 d, session 7); groups of ten, the same settings for vacuum,
# fluid and plug: only --scene and --seed change.
#
# Settings that differ from the engine defaults. To make the pour cheaper (measured in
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
# Grain contacts (session 9, 200-grain vacuum pours at seed 1, benchmarks/results/seed_cases.md packing
# section): with the engine's friction 0.3 and no rolling friction the smooth level-set grains packed to a
# central porosity of 0.325 at 320 grains (the seed study 0.417, poured sand 0.36-0.44); friction 0.5 (quartz)
# and rolling friction 0.1 (for the angularity the smoothed level sets lose) loosen the bed: 200-grain mean
# porosity 0.354 (0.3 / 0) -> 0.362 (0.5 / 0) -> 0.380 (0.5 / 0.1).
material: {friction: 0.5, rolling_friction: 0.1}
# Sleeping grains (lbdem/dem/sleep.py), the same in all three scenes: a resting grain whose top is more than
# 2 mean d below the lowest moving grain is held fixed until the last group is in, then the whole bed is woken
# for the final rest test.  The DEM step on a 260-grain bed drops from 2.4 to 0.39 ms (213 grains asleep); in
# the fluid scene the sleepers are static walls of the lattice (no links, mapping, force; fluid bitwise the
# same).  Its effect on the bed is not resolved above the trajectory noise on 200-grain pours (mean porosity
# -0.0015 / +0.0056 at friction 0.5 / 0.3; depth 3: +0.006); measured at 320 grains against vacuum packs
# without it (seed_cases.md).
sleep: {depth: 2.0}
density: 2650.0
container: {kind: box, size: [1.7375e-3, 1.7375e-3], periodic_lateral: true}
insertion: {mode: groups, group_size: 10, rest_speed: 0.3}
stop: {t_max: 20.0}
output: {interval: 0.05}
plug: {fluid_density: 998.2, viscosity: 1.002e-3, u_over_umf: 0.5}
# fluid (scene fluid; measured with benchmarks/fluid_pack_cost.py, benchmarks/results/seed_cases.md packing
# section): 10 voxels per mean equivalent d (the issue's default; dx 28.5 um, 61 x 61 laterally): one sphere of
# the mean d settles at 34.63 / 34.69 / 34.51 mm/s at 10 / 12 / 16 voxels per d (tau 0.6, float32, 4 d box):
# within 0.35 % of 16 voxels (the smallest grains, 5.5 voxels across: +1.7 %), at 0.58x the nodes of 12;
# tau 0.6 -> 15 DEM steps of 1.72 us per LB step (tau 0.596): lattice Mach 0.054 at the mean grain's settling
# speed (34.7 mm/s), grains' surface speed ~0.065 lattice units in the first group (scaled from 0.0825 measured
# at 12 voxels, tau 0.646; the engine stops at 0.1); the drag does not depend on tau (settling speed within
# 0.12 % from tau 0.55 to 0.8); float32 populations (the same settling speed within 0.015 %).
fluid: {density: 998.2, viscosity: 1.002e-3, voxels_per_diameter: 10.0, tau: 0.6, precision: float32}
