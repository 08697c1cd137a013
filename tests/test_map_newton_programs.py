"""The stability map and `critical_points` share their Newton programs: the map's
Newton finish solves a flutter transition with the program (and onset check) that
`critical_points` then refines it with, so a map and its critical points compile
one Newton program per defining system."""

import json
import os
import subprocess
import sys

# In a fresh process, so that every program is new to it (another test in the same
# worker may already have compiled a Newton program of the same shapes).
_MAP_THEN_POINTS = """
import json
import jax
import jax.monitoring
jax.config.update("jax_enable_x64", True)
import jaxplate as jp

model = jp.build(jp.Design(jp.Plate(), jp.PotentialFlow(circulation_modes=4)), 2)
compiled = []

def listener(event, duration, **kwargs):
    if event == "/jax/core/compile/backend_compile_duration":
        compiled.append(kwargs.get("fun_name", ""))

jax.monitoring.register_event_duration_secs_listener(listener)
smap = jp.stability_map(model, 800.0, num=81)
in_map = len(compiled)
cps = jp.critical_points(model, stability=smap)
print(json.dumps({"compiled": compiled, "in_map": in_map,
                  "kinds": sorted({p.kind for _, p in cps if p is not None}),
                  "converged": all(bool(p.converged) for _, p in cps if p is not None)}))
"""


def test_critical_points_reuse_the_maps_newton_program():
    env = {**os.environ, "JAXPLATE_NO_CACHE": "1"}
    out = subprocess.run([sys.executable, "-c", _MAP_THEN_POINTS], env=env,
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    got = json.loads(out.stdout.strip().splitlines()[-1])
    compiled, in_map = got["compiled"], got["in_map"]
    assert got["kinds"] == ["coupled_mode_flutter", "divergence"], got
    assert got["converged"]
    # The map solved the flutter onset by Newton; critical_points adds the
    # divergence program only.
    # Every start, one or several of a kind, is solved by `_solve`.
    newton = [name for name in compiled if "_solve" in name]
    assert [n for n in compiled[:in_map] if "_solve" in n] == ["jit(_solve)"], compiled
    assert newton == ["jit(_solve)"] * 2, compiled
