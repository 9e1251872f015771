"""``lbdem report``: the HTML validation report of a workflow result folder."""

HELP = "HTML validation report (porosity, permeability vs Kozeny-Carman and truth, profiles, run times)"


def add_arguments(p):
    p.add_argument("result_dir", help="the workflow's result folder (holds k_*.json, profile_*.nc)")
    p.add_argument("--out", required=True, help="output HTML file")
    p.add_argument("--title", default=None, help="report title")


def run(args):
    from ..report import build_report

    out = build_report(args.result_dir, args.out, title=args.title)
    print(f"report written to {out}")
    return 0
