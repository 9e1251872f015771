# Defaults of `lbdem pack` (lbdem.dem.scenes.DEFAULTS; a test keeps the two equal).
# A --config FILE overrides any key; SI units throughout.
seed: 0
density: 2650.0              # kg/m^3 of library grains (library.h5 has no density; quartz sand); a YAML spec's own density wins
gravity: 9.81                # m/s^2, along -z
dt: null                     # s; null = min(0.05 central, 0.1 worst-lever contact duration) (lbdem.dem.simulation)
threads: auto                # numba threads of the DEM: a number, or auto (all from 20000 grains or 50000 level-set nodes, else 1)
material:
  law: hertz                 # hertz | linear
  youngs_modulus: null       # Pa; null = engine default (settled-bed overlap < 0.5 % of d)
  poisson: 0.25
  stiffness: null            # N/m, linear law; null = engine default
  restitution: 0.5
  friction: 0.3
  rolling_friction: 0.0
  wall_friction: null        # friction against the container walls; null = friction
container:
  kind: cylinder             # box | periodic | cylinder
  diameter: 10.0e-3          # m (cylinder)
  size: null                 # m: [lx, ly] (box) or [lx, ly, lz] (periodic); null = 6 mean diameters
  periodic_lateral: false    # box: periodic in x and y
  height: null               # m; null = bed height estimate + insertion space
insertion:
  mode: groups               # groups | rain | as_segmented
  group_size: 10
  drop_height: 1.0           # gap between bed top and the insertion layer, in mean diameters
  rest_speed: 0.1            # next group when every grain of the last is slower, in sqrt(g d)
  max_interval: 0.5          # s: next group at the latest after this
  gap: 0.1                   # extra spacing of insertion sites, fraction of a bounding diameter
  jitter: 0.25               # random site offset, fraction of a bounding radius
  separate_tol: 0.005        # as_segmented: separate overlaps until below this x d
stop:
  ke_rel: 1.0e-5             # at rest: mean KE per grain < ke_rel * m g d ...
  speed_rel: 0.05            # ... and max speed < speed_rel * sqrt(g d) (5 mm/s for 1 mm grains)
  t_max: 10.0                # s, time limit (reported as stop reason "time limit")
  check_interval: 2.0e-3     # s between insertion / stop checks
  min_time: 0.0              # s, never stop before
  rest_window: 2.0           # both must hold this long, in sqrt(d / g)
output:
  interval: 0.05             # s between trajectory frames in packing.h5 (0 = final state only)
sleep:                         # resting grains deep in the bed held fixed until the end (lbdem/dem/sleep.py)
  depth: null                # mean diameters below the lowest moving grain; null = off
  speed: 0.05                # slow below this, in sqrt(g d)
  window: 2.0                # slow for this long, in sqrt(d / g)
plug:
  superficial_velocity: null # m/s upward; null = u_over_umf * u_mf (Wen & Yu)
  u_over_umf: 0.5
  fluid_density: 1000.0      # kg/m^3
  viscosity: 1.0e-3          # Pa s
  closure: di_felice         # di_felice | richardson_zaki (see lbdem/dem/drag.py)
  voidage_cell: 4.0          # local-voidage node spacing, in mean diameters
fluid:                       # scene fluid: grains in the LBM fluid (lbdem/dem/fluid_scene.py)
  density: 1000.0            # kg/m^3
  viscosity: 1.0e-3          # Pa s (dynamic)
  voxels_per_diameter: 10.0  # lattice spacing = mean equivalent diameter / this (warned when the
                             # smallest grain gets < 6 voxels; the lattice height follows the bed)
  tau: null                  # null = lattice Mach 0.05 at the grains' largest speed (terminal or free
                             # fall; at most 1, at least 0.515: lbdem/dem/fluid_scene.py)
                             # a number = the largest tau: the LB step is a whole number of DEM
                             # steps, so the tau used (packing.h5: settings fluid.tau) is at or below it
  precision: float64         # float64 | float32
  map_tolerance: 0.01        # voxels: a grain that moved less than this (centre + rotation at its
                             # bounding radius) from the pose last mapped stays mapped there (its
                             # velocity still acts); 0 = re-map every grain every LB step
  threads: auto              # numba threads of the LB steps (not the DEM's `threads`): a number, or
                             # auto = all (NUMBA_NUM_THREADS), one while the machine is oversubscribed
