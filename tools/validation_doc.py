#!/usr/bin/env python3
"""Copies the results of the validation runs into docs/validation/ and writes the tables of
docs/validation/README.md (between the <!-- tables --> markers).

Run after tools/run_validation.sh, tools/run_sensitivity.sh and tools/run_restpour.sh:
    python3 tools/validation_doc.py [RUNS]          (RUNS defaults to runs/)
A block of tables is rewritten only when all of its runs are in RUNS (the other is kept).
"""
import csv, json, math, os, re, shutil, sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RUNS = sys.argv[1] if len(sys.argv) > 1 else os.path.join(ROOT, "runs")
OUT = os.path.join(ROOT, "docs", "validation")
CASES = [  # (run, label, paper rate g/s)
    ("heap-reduced-57", "57.2 g/s", 57.2),
    ("heap-reduced-73", "73.0 g/s", 73.0),
    ("heap-reduced-88", "88.3 g/s", 88.3),
    ("heap-reduced-93", "92.9 g/s", 92.9),
    ("heap-reduced-88-sidewalls", "88.3 g/s, side walls", 88.3),
    ("heap-reduced-88-restpour", "88.3 g/s, rest pour", 88.3),
]
REST = [  # the rest-pour set (tools/run_restpour.sh)
    ("heap-reduced-57-rest", "57.2 g/s, rest", 57.2),
    ("heap-reduced-73-rest", "73.0 g/s, rest", 73.0),
    ("heap-reduced-88-rest", "88.3 g/s, rest", 88.3),
    ("heap-reduced-93-rest", "92.9 g/s, rest", 92.9),
]
# the table blocks of README.md: (marker, cases, compare directory of the pooled fit);
# a block is rewritten only when every one of its runs is in RUNS
BLOCKS = [("tables", CASES, "compare-rates"), ("rest-tables", REST, "compare-rest")]
PER_RUN = ["summary.json", "analysis.json", "profiles.csv", "map_speed.png", "mu_I.png"]
MAIN_FIGS = ["velocity", "log_velocity", "shear_rate", "phi", "tau_xz", "sigma_zz", "mu_I", "phi_I", "map_speed", "map_inertial", "streamlines"]
COMPARE = {"compare-rates": ["profiles_velocity", "profiles_log_velocity", "profiles_phi", "profiles_sigma_zz", "profiles_tau_xz", "mu_I", "phi_I"],
           "compare-sidewalls": ["profiles_velocity", "mu_I", "phi_I"],
           "compare-pour": ["profiles_velocity", "mu_I", "phi_I"],
           "compare-rest": ["profiles_velocity", "profiles_phi", "mu_I", "phi_I"],
           "compare-rest-fall": ["profiles_velocity", "mu_I", "phi_I"]}


def engine_seconds(run):
    """Wall time of the time stepping, from the steps/s column of thermo.csv (each row covers
    the steps since the previous one). Unlike the log's per-session totals this survives a
    session that was killed; rows repeated after a resume count once."""
    rate = {}
    try:
        for r in csv.DictReader(open(os.path.join(RUNS, run, "thermo.csv"))):
            rate[int(r["step"])] = float(r["steps_per_s"])
    except FileNotFoundError:
        return None
    total, prev = 0.0, 0
    for step in sorted(rate):
        if rate[step] > 0:
            total += (step - prev) / rate[step]
        prev = step
    return total


def scenario_width(path):
    """L_y of a run from its resolved scenario (the [domain] lo and hi)."""
    import tomllib
    dom = tomllib.load(open(path, "rb"))["domain"]
    return dom["hi"][1] - dom["lo"][1]


def profile_flux(path, rho_p, dz):
    """Mass flux per unit width through the analysis region from the profiles:
    the sum over bins of rho_p phi v_xp dz_p (bins without a velocity are skipped)."""
    q = 0.0
    for r in csv.DictReader(open(path)):
        v, phi = float(r["v_xp"]), float(r["phi"])
        if not (math.isnan(v) or math.isnan(phi)):
            q += rho_p * phi * v * dz
    return q


def fmt(v, nd=3):
    return "n/a" if v is None else f"{v:.{nd}f}"


def collect(cases):
    """The rows of the runs of `cases` found in RUNS, their files copied to OUT; None when
    one of them is missing (its block of tables is then left as it is)."""
    rows = []
    for run, label, rate in cases:
        src = os.path.join(RUNS, run, "analysis")
        if not os.path.exists(os.path.join(src, "summary.json")):
            print("missing", run)
            return None
    for run, label, rate in cases:
        src = os.path.join(RUNS, run, "analysis")
        dst = os.path.join(OUT, run)
        os.makedirs(dst, exist_ok=True)
        for f in PER_RUN:
            shutil.copy(os.path.join(src, f), dst)
        if run == "heap-reduced-88":
            for f in MAIN_FIGS:
                shutil.copy(os.path.join(src, f + ".png"), os.path.join(OUT, "figures", f"{run}-{f}.png"))
        s = json.load(open(os.path.join(src, "summary.json")))
        s["_analysis"] = a = json.load(open(os.path.join(src, "analysis.json")))
        width = scenario_width(os.path.join(RUNS, run, "scenario.toml"))
        s["_flux"] = width * profile_flux(os.path.join(src, "profiles.csv"), a["rho_p"], a["bin_thickness"])
        info = json.load(open(os.path.join(RUNS, run, "run_info.json")))
        secs = engine_seconds(run)
        rows.append((run, label, rate, s, info, secs))
    return rows


def tables(rows, pooled_dir, rate_runs):
    """The lines of one block of tables."""
    t = []
    t.append("| run | target inflow (g/s) | inflow / outflow (g/s) | simulated time (s) | steps | wall time of the stepping (min) |")
    t.append("| --- | --- | --- | --- | --- | --- |")
    for run, label, rate, s, info, secs in rows:
        t.append(f"| `{run}` ({label}) | {rate / 1.5:.2f} | {s['inflow_g_per_s']:.2f} / {s['outflow_g_per_s']:.2f} | {info['time']:.3f} | {info['step']} | {fmt(secs / 60 if secs else None, 0)} |")
    t.append("")
    t.append("| quantity | paper | " + " | ".join(label for _, label, _, _, _, _ in rows) + " |")
    t.append("| --- | --- | " + " | ".join("---" for _ in rows) + " |")
    def row(name, paper, get):
        cells = []
        for _, _, _, s, _, _ in rows:
            try:
                cells.append(get(s))
            except (TypeError, KeyError):
                cells.append("n/a")
        t.append(f"| {name} | {paper} | " + " | ".join(cells) + " |")
    row("surface angle (deg)", "21.6", lambda s: f"{s['surface_angle_deg']:.2f} ± {s['surface_angle_stderr_deg']:.2f}")
    row("mu plateau (I < 0.09)", "0.36", lambda s: fmt(s["mu_plateau"]))
    row("mu0 (ln fit, I < 0.1)", "0.38", lambda s: f"{s['fit_mu']['mu0']:.3f} ± {s['fit_mu']['mu0_stderr']:.3f}")
    row("alpha (ln)", "0.0012", lambda s: f"{s['fit_mu']['alpha']:.4f} ± {s['fit_mu']['alpha_stderr']:.4f}")
    row("alpha (log10)", "-", lambda s: f"{s['fit_mu_log10']['alpha']:.4f} ± {s['fit_mu_log10']['alpha_stderr']:.4f}")
    row("phi0 (ln fit, I < 0.1)", "0.598", lambda s: f"{s['fit_phi']['phi0']:.3f} ± {s['fit_phi']['phi0_stderr']:.3f}")
    row("beta (ln)", "0.0049", lambda s: f"{s['fit_phi']['beta']:.4f} ± {s['fit_phi']['beta_stderr']:.4f}")
    row("beta (log10)", "-", lambda s: f"{s['fit_phi_log10']['beta']:.4f} ± {s['fit_phi_log10']['beta_stderr']:.4f}")
    row("mu of the ln fit at I = 0.01", "0.374 (ln) or 0.378 (log10)",
        lambda s: f"{s['fit_mu']['mu0'] + s['fit_mu']['alpha'] * math.log(0.01):.3f}")
    row("phi of the ln fit at I = 0.01", "0.621 (ln) or 0.608 (log10)",
        lambda s: f"{s['fit_phi']['phi0'] - s['fit_phi']['beta'] * math.log(0.01):.3f}")
    row("mu plateau / tan(surface angle)", "0.36 / 0.396 = 0.91",
        lambda s: fmt(s["mu_plateau"] / math.tan(math.radians(s["surface_angle_deg"]))))
    row("depth where I falls below 0.09 (d)", "about 10", lambda s: fmt(s["_analysis"]["depth_i_009_d"], 1))
    row("velocity decay length (d)", "-", lambda s: fmt(s["velocity_decay_length_d"], 2))
    row("Cauchy slope ratio sigma_zz", "1", lambda s: fmt(s["cauchy"]["sigma_zz_slope_ratio"]))
    row("Cauchy slope ratio tau_xz", "1", lambda s: fmt(s["cauchy"]["tau_xz_slope_ratio"]))
    row("mass flux through the region from the profiles / inflow (g/s)", "-",
        lambda s: f"{s['_flux']:.1f} / {s['inflow_g_per_s']:.1f}")
    row("samples", "-", lambda s: str(s["n_samples"]))
    rates = [s for run, _, _, s, _, _ in rows if run in rate_runs]
    if len(rates) >= 2:
        angles = [s["surface_angle_deg"] for s in rates]
        t.append("")
        t.append(f"Surface angle over the {len(rates)} flow rates: {min(angles):.2f} to {max(angles):.2f} deg "
                 f"(mean {sum(angles) / len(angles):.2f}, spread {max(angles) - min(angles):.2f} deg; paper: 21.6 deg at all four).")
    pooled = os.path.join(OUT, pooled_dir, "compare.json")
    if os.path.exists(pooled):
        c = json.load(open(pooled))
        fm, fp = c["fit_mu"], c["fit_phi"]
        t.append(f"Pooled over the four rates ({c['n_points']} bins with I < 0.1): mu = {fm['mu0']:.3f} ± {fm['mu0_stderr']:.3f} "
                 f"+ ({fm['alpha']:.4f} ± {fm['alpha_stderr']:.4f}) ln I (R^2 {fm['r2']:.2f}); phi = {fp['phi0']:.3f} ± {fp['phi0_stderr']:.3f} "
                 f"- ({fp['beta']:.4f} ± {fp['beta_stderr']:.4f}) ln I (R^2 {fp['r2']:.2f}).")
    return t


def main():
    os.makedirs(os.path.join(OUT, "figures"), exist_ok=True)
    for c, figs in COMPARE.items():
        src = os.path.join(RUNS, c)
        if not os.path.exists(src):
            continue
        dst = os.path.join(OUT, c)
        os.makedirs(dst, exist_ok=True)
        shutil.copy(os.path.join(src, "compare.json"), dst)
        for f in figs:
            shutil.copy(os.path.join(src, f + ".png"), dst)
    readme = os.path.join(OUT, "README.md")
    text = open(readme).read() if os.path.exists(readme) else "<!-- tables -->\n<!-- /tables -->\n"
    for marker, cases, pooled_dir in BLOCKS:
        rows = collect(cases)
        if rows is None:
            print(f"kept the block '{marker}' of {readme} as it is")
            continue
        t = tables(rows, pooled_dir, [run for run, _, _ in cases[:4]])
        block = f"<!-- {marker} -->\n" + "\n".join(t) + f"\n<!-- /{marker} -->"
        pattern = f"<!-- {marker} -->.*<!-- /{marker} -->"
        if re.search(pattern, text, flags=re.S):
            text = re.sub(pattern, lambda _: block, text, flags=re.S)
        else:
            text += "\n" + block + "\n"
        print("\n".join(t))
    open(readme, "w").write(text)


if __name__ == "__main__":
    main()
