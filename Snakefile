# lbdem workflow: CT stack (synthetic or real) -> segmented grains -> grain library ->
# DEM packings (vacuum, plug flow) -> voxelised beds -> LBM permeability ->
# porosity profiles, Kozeny-Carman comparisons -> validation report.
#
#   snakemake -c2                          # default config/config.yaml (small, minutes)
#   snakemake -c2 --configfile my.yaml     # e.g. stack: my_scan.tif, voxel_size: 5e-6
#
# Each rule calls one `lbdem` command; a changed parameter reruns exactly the stages
# downstream of it (Snakemake tracks params and code changes).

from snakemake.utils import validate

configfile: "config/config.yaml"
validate(config, "workflow/schemas/config.schema.yaml")

SYNTH = not config.get("stack")
NAME = config["case"] if SYNTH else Path(config["stack"]).stem
OUT = f"{config['outdir']}/{NAME}"
SCENES = config["pack"]["scenes"]
VS_OPT = f"--voxel-size {config['voxel_size']}" if config.get("voxel_size") else ""

include: "workflow/rules/common.smk"
include: "workflow/rules/synth.smk"
include: "workflow/rules/segment.smk"
include: "workflow/rules/pack.smk"
include: "workflow/rules/permeability.smk"
include: "workflow/rules/report.smk"


rule all:
    input:
        f"{OUT}/report.html",
