rule segment:
    input:
        stack_path(),
    output:
        f"{OUT}/seg.h5",
    params:
        filt=config["segment"]["filter"],
        vs=VS_OPT,
    log:
        f"{OUT}/logs/segment.log",
    benchmark:
        f"{OUT}/benchmarks/segment.tsv"
    threads: 2
    shell:
        "lbdem segment {input} --out {output} --filter {params.filt} {params.vs} > {log} 2>&1"


rule grains:
    input:
        f"{OUT}/seg.h5",
    output:
        f"{OUT}/library.h5",
    params:
        nodes=config["grains"]["nodes"],
        border="--exclude-border" if config["grains"].get("exclude_border") else "",
    log:
        f"{OUT}/logs/grains.log",
    benchmark:
        f"{OUT}/benchmarks/grains.tsv"
    shell:
        "lbdem grains {input} --out {output} --nodes {params.nodes} {params.border} > {log} 2>&1"
