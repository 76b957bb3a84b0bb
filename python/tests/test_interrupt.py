"""The GIL is released while stepping; Ctrl-C stops a long call cleanly."""

import signal
import subprocess
import sys
import textwrap
import threading
import time

import pericloth

SCRIPT = textwrap.dedent(
    """
    import sys, time, pericloth
    sim = pericloth.Simulation(pericloth.Scene.builtin("cloth-over-ball"), threads=1)
    print("ready", flush=True)
    started = time.perf_counter()
    try:
        if sys.argv[1] == "advance":
            sim.advance(1000)
        else:
            sim.run(sys.argv[2], frames=1000)
    except KeyboardInterrupt:
        print(f"interrupted after {time.perf_counter() - started:.2f} s at t = {sim.time}", flush=True)
        sys.exit(3)
    sys.exit(0)
    """
)


def interrupt(*args):
    child = subprocess.Popen([sys.executable, "-c", SCRIPT, *args], stdout=subprocess.PIPE, text=True)
    assert child.stdout.readline().strip() == "ready"
    time.sleep(1.5)
    sent = time.perf_counter()
    child.send_signal(signal.SIGINT)
    out, _ = child.communicate(timeout=60)
    return child.returncode, out, time.perf_counter() - sent


def test_ctrl_c_stops_advance_between_steps():
    code, out, latency = interrupt("advance")
    assert code == 3, out
    assert "interrupted after" in out
    assert latency < 5.0, f"took {latency:.1f} s to stop"


def test_ctrl_c_stops_a_run_with_complete_resumable_outputs(tmp_path, cli):
    out_dir = tmp_path / "run"
    code, out, latency = interrupt("run", str(out_dir))
    assert code == 3, out
    assert latency < 10.0, f"took {latency:.1f} s to stop"
    ck = pericloth.read_checkpoint(out_dir)
    assert 0 <= ck["frame"] < 1000
    assert (out_dir / f"frame_{ck['frame']:05d}.ply").is_file()
    assert pericloth.check(out_dir)[-1]["intersections"] == 0
    # the CLI resumes it for one more frame
    subprocess.run([str(cli), "run", "--resume", str(out_dir), "--frames", str(ck["frame"] + 1),
                    "--quiet"], check=True, capture_output=True)
    assert pericloth.read_checkpoint(out_dir)["frame"] == ck["frame"] + 1


def test_the_gil_is_released_while_stepping():
    sim = pericloth.Simulation(pericloth.Scene.builtin("cloth-over-ball", quality="ci"), threads=1)
    ticks = 0
    done = threading.Event()

    def count():
        nonlocal ticks
        while not done.is_set():
            ticks += 1
            time.sleep(0.001)

    counter = threading.Thread(target=count)
    counter.start()
    started = time.perf_counter()
    frames = 0
    while time.perf_counter() - started < 0.5:
        sim.advance(1)
        frames += 1
    elapsed = time.perf_counter() - started
    done.set()
    counter.join()
    # the counter kept running through the steps: with the GIL held it would tick about once
    # per call (frames), not once per millisecond
    assert ticks > max(0.3 * elapsed / 0.0011, 3 * frames), (ticks, elapsed, frames)
