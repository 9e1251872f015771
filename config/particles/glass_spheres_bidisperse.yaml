# Bidisperse glass spheres: one entry per size.  SI units.
density: 2500          # kg/m^3
particles:
  - shape: sphere
    diameter: 1.0e-3   # m
    count: 150
  - shape: sphere
    diameter: 1.5e-3   # m
    count: 50
