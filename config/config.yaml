# Default lbdem workflow: small, minutes on 2 cores, end to end.
# Either a synthetic case (data_synth) or a real stack:
#   stack: path/to/stack.tif   voxel_size: 5.0e-6   (m)
case: sphere-bed-A          # data_synth case name; ignored when `stack` is set
seed: 0
size: null                  # voxels per side for sand cases (null = case default)
stack: null                 # path to a real CT stack (any format lbdem.io reads)
voxel_size: null            # m; needed when the stack's metadata has none
outdir: results

segment:
  filter: gaussian          # measured best with the volume-preserving threshold (benchmarks/results/segmentation.md)

grains:
  nodes: 300                # surface nodes per grain for the DEM
  exclude_border: true

pack:
  scenes: [vacuum, plug]    # DEM scenes to run (fluid comes with the LBM coupling)
  config: config/dem_workflow.yaml  # glass density for the default sphere bed; see the file

voxelise:
  voxel_size: null          # m; null = the stack's voxel size

permeability:
  axis: z
  boundary: sealed
  collision: trt
  tau: 1.0
  tol: 1.0e-5
  max_steps: 50000
  precision: float64
