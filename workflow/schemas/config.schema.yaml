$schema: "https://json-schema.org/draft/2020-12/schema"
description: lbdem workflow configuration
type: object
properties:
  case: {type: string}
  seed: {type: integer, minimum: 0}
  size: {type: [integer, "null"], minimum: 16}
  stack: {type: [string, "null"]}
  voxel_size: {type: [number, "null"], exclusiveMinimum: 0}
  outdir: {type: string}
  segment:
    type: object
    properties:
      filter: {type: string, enum: [gaussian, median, bilateral, nlmeans, tv, none]}
  grains:
    type: object
    properties:
      nodes: {type: integer, minimum: 20}
      exclude_border: {type: boolean}
  pack:
    type: object
    properties:
      scenes:
        type: array
        items: {type: string, enum: [vacuum, plug]}
      config: {type: string}
  voxelise:
    type: object
    properties:
      voxel_size: {type: [number, "null"], exclusiveMinimum: 0}
  permeability:
    type: object
    properties:
      axis: {type: string, enum: [x, y, z]}
      boundary: {type: string, enum: [sealed, periodic]}
      collision: {type: string, enum: [trt, bgk]}
      tau: {type: number, exclusiveMinimum: 0.5}
      tol: {type: number, exclusiveMinimum: 0}
      max_steps: {type: integer, minimum: 1}
      precision: {type: string, enum: [float64, float32]}
required: [case, outdir, segment, grains, pack, permeability]
