# Glass cylinders of aspect ratio L/D = 4 (as in the seed study's settling cylinders).
density: 2500          # kg/m^3
particles:
  - shape: cylinder
    diameter: 1.0e-3   # m
    length: 4.0e-3     # m, along the body z axis
    count: 100
