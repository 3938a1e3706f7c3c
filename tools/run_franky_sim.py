"""franky-sim's MuJoCo FR3 as an FCI server on a free 127.x.y.z loopback address, headless.
Prints ``HOST <address>`` once it listens, then serves until killed (SIGTERM / Ctrl-C).
Used by the tests and benchmarks/franka_emulators.py: ``python tools/run_franky_sim.py``."""
import signal
import sys


def main() -> int:
    try:
        import franky_sim
        from franky_sim.mujoco_simulator import MujocoSimulator
    except ImportError as e:
        print(f"franky-sim is not installed ({e}): pip install franky-sim", file=sys.stderr)
        return 2
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
    with MujocoSimulator(enable_visualization=False) as sim:
        robot = sim.add_robot()
        with franky_sim.SimulationServer(sim) as server:
            print("HOST", robot.hostname, flush=True)
            try:
                server.run_forever()
            except KeyboardInterrupt:
                pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
