def stack_path():
    return f"{OUT}/stack.tif" if SYNTH else config["stack"]


def beds():
    """Pore images whose permeability and profile the report compares."""
    names = ["xmt"] + [f"bed_{s}" for s in SCENES]
    if SYNTH:
        names.insert(0, "truth")
    return names


def pore_file(wildcards):
    n = wildcards.bed
    if n == "truth":
        return f"{OUT}/truth.nc"
    if n == "xmt":
        return f"{OUT}/seg.h5"
    return f"{OUT}/{n}.nc"
