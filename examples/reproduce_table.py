# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#   kernelspec:
#     name: python3
#     display_name: Python 3
# ---

# %% [markdown]
# # Reproduce a table of the paper: P1 Table 1
#
# Chen, Shi, Nan, Ren (2016), Table 1: IAE, ISDE, IAV and ISDV of the schemes S1, S2, S3 on
# the spring–mass–damper, case 1, behind a saturation at the paper's nominal `v_max`.
# `dynsurf reproduce chen2016` computes every table of the paper (docs/reproduction.md); this
# notebook runs only Table 1, with the same functions, and compares each value with the
# paper's.  Each run is 5 s of simulated time and takes milliseconds once numba's cache is
# warm.  Open it as a notebook with `jupytext --to notebook examples/reproduce_table.py`, or
# run it: `python examples/reproduce_table.py`.

# %%
from dynsurf.studies import chen2016

CASE = "smd-case1"
specs = [s for s in chen2016.plan() if s.case == CASE and s.role == "nominal"]
sc = chen2016.case_scenario(CASE)
print(f"{CASE}: {sc.scenario.description}".replace(" = ", ": "))  # name = value lines are results
print(f"runs: {', '.join(s.scheme for s in specs)} at v_max {specs[0].v_max:g} N")

# %% [markdown]
# Run every scheme (`chen2016.execute` is what the study runs: the scenario with the
# scheme's overrides, simulated, its metrics computed by the engine's online accumulators).

# %%
outcomes = [chen2016.execute(s) for s in specs]
for o in outcomes:
    print(f"{o.spec.scheme}: {o.status_message}, {o.wall:.3f} s")

# %% [markdown]
# Ours against the paper: `name = ours -> paper (deviation %)`.  The paper prints 4
# decimals and leaves some parameters open; docs/reproduction.md explains each deviation
# (and the `calibrated/` scenarios fit the open parameters to the published values).

# %%
for o in outcomes:
    paper = chen2016.paper_values(o.spec)
    label = o.spec.scheme.replace("-", "_")  # S2-nr -> S2_nr
    for k in ("IAE", "ISDE", "IAV", "ISDV"):
        ours, theirs = o.metrics[k], paper.get(k)
        if theirs:
            dev = 100 * chen2016.rel_dev(ours, theirs)
            print(f"  {label}.{k} = {ours:.6g} -> {theirs:.6g} ({dev:+.2f} %)")
        else:
            print(f"  {label}.{k} = {ours:.6g}")

# %% [markdown]
# The same table as `dynsurf reproduce` prints it (at most 100 columns wide; its two title
# lines are left out here).

# %%
table = chen2016.table_text(chen2016.Outcomes(outcomes), CASE)
print("\n".join(table.splitlines()[2:]))
