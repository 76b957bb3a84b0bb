"""Drives a handle from Python: the hanging cloth's pinned edge is swung sideways and back
by a target set before every step (through the same swept, certified path as a scripted
handle), and every frame's positions are kept as NumPy arrays.

    python python/examples/drive_handle.py [--quality ci] [--frames 30]
"""

import argparse

import numpy as np

import pericloth


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--quality", default="ci")
    parser.add_argument("--frames", type=int, default=30)
    args = parser.parse_args()

    sim = pericloth.Simulation(pericloth.Scene.builtin("hanging-cloth", quality=args.quality))
    pinned = sim.handle_vertices(0)
    start = sim.positions[pinned]
    frames = [sim.positions]
    for _ in range(args.frames):
        for _ in range(sim.steps_per_frame):
            # 10 cm side to side at 1 Hz
            offset = np.array([0.1 * np.sin(2 * np.pi * (sim.time + sim.time_step)), 0.0, 0.0])
            sim.set_handle_target(0, start + offset)
            report = sim.step()
        frames.append(sim.positions)
        print(f"t = {sim.time:.3f} s, force residual {report['force_residual']:.2e} "
              f"({'solved' if report['solved'] else 'NOT solved'})")
    motion = np.stack(frames)
    print("positions:", motion.shape, "mean x of the free cloth per frame:",
          np.round(motion[:, :, 0].mean(axis=1)[::5], 4))


if __name__ == "__main__":
    main()
