rule synth:
    output:
        stack=f"{OUT}/stack.tif",
        truth=f"{OUT}/truth.nc",
    params:
        case=config["case"],
        seed=config["seed"],
        size=f"--size {config['size']}" if config.get("size") else "",
    log:
        f"{OUT}/logs/synth.log",
    benchmark:
        f"{OUT}/benchmarks/synth.tsv"
    shell:
        "lbdem synth --case {params.case} --seed {params.seed} {params.size} "
        "--out $(dirname {output.stack}) > {log} 2>&1"
