"""A sweep sharded over two local processes (`jax.distributed` on the loopback
address, two CPU devices each, JAX's CPU collectives) gives the single-process
result in every process, and refuses designs that differ between processes."""

import json
import os
import pickle
import socket
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

import jaxplate as jp

CHILD = textwrap.dedent("""
    import json, pickle, sys
    import jax
    port, rank, path = sys.argv[1], int(sys.argv[2]), sys.argv[3]
    jax.config.update("jax_enable_x64", True)
    jax.distributed.initialize(f"127.0.0.1:{port}", num_processes=2, process_id=rank,
                               coordinator_bind_address=f"127.0.0.1:{port}",
                               initialization_timeout=120, heartbeat_timeout_seconds=30)
    import jaxplate as jp
    with open(path, "rb") as f:
        point, panel, designs = pickle.load(f)
    f = jp.critical_speed_function(point, panel, (2, 1))
    other = jax.tree.map(lambda x: x * (1 + 1e-9 * rank), designs)
    try:
        jp.sweep(f, other, progress=False)
        refused = ""
    except ValueError as e:
        refused = str(e)
    res = jp.sweep(f, designs, chunk_size=2, progress=True)
    print(json.dumps({"values": res.values.tolist(), "stats": res.stats, "refused": refused,
                      "processes": jax.process_count(), "rank": jax.process_index()}))
""")
# What a JAX build without CPU collectives answers a computation over two processes.
NO_COLLECTIVES = ("Multiprocess computations aren't implemented on the CPU backend",
                  "make_gloo_tcp_collectives")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _run_pair(folder, timeout=300):
    """Both processes' `(returncode, stdout, stderr)`. When one fails, or at the
    timeout, the other is killed (it would wait for its peer until its own)."""
    flags = os.environ.get("XLA_FLAGS", "")
    env = dict(os.environ, JAX_PLATFORMS="cpu", OPENBLAS_NUM_THREADS="1",
               XLA_FLAGS=f"{flags} --xla_force_host_platform_device_count=2".strip())
    port = _free_port()
    logs = [(folder / f"out{rank}", folder / f"err{rank}") for rank in (0, 1)]
    procs = []
    try:
        for rank, (out, err) in enumerate(logs):
            with open(out, "w") as o, open(err, "w") as e:
                procs.append(subprocess.Popen(
                    [sys.executable, "-c", CHILD, str(port), str(rank),
                     str(folder / "problem.pkl")], stdout=o, stderr=e, env=env))
        deadline = time.monotonic() + timeout
        while any(p.poll() is None for p in procs) and time.monotonic() < deadline:
            if any(p.poll() not in (None, 0) for p in procs):
                break
            time.sleep(0.2)
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
            p.wait()
    if time.monotonic() >= deadline:
        pytest.fail(f"the two sweep processes did not finish in {timeout} s")
    return [(p.returncode, out.read_text(), err.read_text()) for p, (out, err)
            in zip(procs, logs)]


def test_sweep_over_two_processes_equals_one_process(tmp_path):
    panel = jp.Design(jp.Plate(h=0.002, E=7e10, rho=2700.0),
                      jp.PistonTheory(mach=2.0, aerodynamic_damping=False))
    v_hi = float(panel.fluid.speed_for_lambda(panel.plate, 800.0))
    point = [p for _, p in jp.critical_points(jp.build(panel, (2, 1)), v_hi, num=11)
             if p is not None and p.kind == "coalescence_flutter"][0]
    designs, _ = jp.design_grid(panel, {"plate.h": [0.0019, 0.002, 0.0021],
                                        "fluid.mach": [1.8, 2.2]})
    (tmp_path / "problem.pkl").write_bytes(pickle.dumps((point, panel, designs)))
    for _ in range(3):  # the free port may be taken before the coordinator binds it
        runs = _run_pair(tmp_path)
        if not any(rc and "failed to add port" in err.lower() for rc, _, err in runs):
            break
    for rc, _, err in runs:
        if rc and any(m in err for m in NO_COLLECTIVES):
            pytest.skip("this JAX build has no CPU collectives (gloo) for several processes")
    for rc, out, err in runs:
        assert rc == 0, err[-3000:]
    results = [json.loads(out.strip().splitlines()[-1]) for _, out, _ in runs]
    single = jp.sweep(jp.critical_speed_function(point, panel, (2, 1)), designs,
                      progress=False)
    assert single.num_failed == 0
    for rank, r in enumerate(results):
        assert r["processes"] == 2 and r["rank"] == rank
        np.testing.assert_allclose(r["values"], single.values, rtol=1e-12)
        s = r["stats"]
        # Four devices, two in each process, each holding one design of a chunk of 4.
        assert s["num_devices"] == 4 and s["output_devices"] == 4
        assert s["output_shard_shape"] == [1]
        assert s["chunk_size"] == 4 and s["num_chunks"] == 2 and s["padding"] == 2
        assert "differ between processes (processes [1]" in r["refused"]
    # The progress bar is drawn by the first process only.
    assert "sweep: " in runs[0][2] and "sweep: " not in runs[1][2]
