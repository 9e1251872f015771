rule permeability:
    input:
        pore_file,
    output:
        f"{OUT}/k_{{bed}}.json",
    params:
        p=config["permeability"],
    log:
        f"{OUT}/logs/permeability_{{bed}}.log",
    benchmark:
        f"{OUT}/benchmarks/permeability_{{bed}}.tsv"
    threads: 2
    shell:
        "NUMBA_NUM_THREADS={threads} lbdem permeability {input} --dataset pore "
        "--axis {params.p[axis]} --boundary {params.p[boundary]} "
        "--collision {params.p[collision]} --tau {params.p[tau]} --tol {params.p[tol]} "
        "--max-steps {params.p[max_steps]} --precision {params.p[precision]} "
        "--region bed --json {output} > {log} 2>&1"


rule profile:
    input:
        bed=pore_file,
        seg=f"{OUT}/seg.h5",
    output:
        f"{OUT}/profile_{{bed}}.nc",
    log:
        f"{OUT}/logs/profile_{{bed}}.log",
    shell:
        "lbdem profile {input.bed} --grain-diameter-from {input.seg} --out {output} > {log} 2>&1"
