rule report:
    input:
        k=expand(f"{OUT}/k_{{bed}}.json", bed=beds()),
        profiles=expand(f"{OUT}/profile_{{bed}}.nc", bed=beds()),
    output:
        f"{OUT}/report.html",
    log:
        f"{OUT}/logs/report.log",
    shell:
        "lbdem report $(dirname {output}) --out {output} > {log} 2>&1"
