"""franka-sim's FR3 emulator (its own venv: ``make franka-sim``) as an FCI server on a free
127.0.1.x loopback address, with the robot's reflexes when asked, headless. Prints
``HOST <address>`` once it listens, then serves until killed.

    .venv-franka-sim/bin/python tools/run_franka_sim.py --mjcf DIR/fr3.xml [--reflexes]

``--mjcf``: the FR3 MJCF (franka-sim downloads one on first use otherwise; none here):
franky-sim's ``fr3.xml``, beside a folder ``assets`` holding franky-sim's ``meshes/``
(``prepare_mjcf`` in tests/test_franka.py makes one). ``--reflexes``: libfranka's motion
limits (joint position, velocity, acceleration, jerk, torque rate) and communication
constraints (20 lost command cycles) abort a motion, as the real robot does. The gripper
server is off (its port 1338 is not needed)."""
import argparse
import os
import socket
import sys
import threading
import time

COMMAND_PORT = 1337         # libfranka's fixed FCI port: one emulator per address


def free_address() -> str:
    for k in range(1, 255):
        host = f"127.0.1.{k}"
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        try:
            s.bind((host, COMMAND_PORT))
            return host
        except OSError:
            continue
        finally:
            s.close()
    raise SystemExit("no free 127.0.1.x address for port 1337")


def say_when_listening(host: str) -> None:
    """``HOST host`` once the server holds the port (a bind of ours fails), without a
    connection that the server would take for a client."""
    while True:
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        try:
            s.bind((host, COMMAND_PORT))
        except OSError:
            print("HOST", host, flush=True)
            return
        finally:
            s.close()
        time.sleep(0.05)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mjcf", required=True)
    ap.add_argument("--reflexes", action="store_true")
    args = ap.parse_args()
    os.environ["FR3_MJCF"] = args.mjcf
    try:
        from franka_sim import FrankaSimServer
    except ImportError as e:
        print(f"franka-sim is not installed ({e}): make franka-sim", file=sys.stderr)
        return 2
    host = free_address()
    server = FrankaSimServer(host=host, enable_gripper=False, physics="mujoco",
                             enforce_comm_constraints=args.reflexes,
                             enforce_motion_limits=args.reflexes)
    threading.Thread(target=say_when_listening, args=(host,), daemon=True).start()
    try:
        server.start()
    except KeyboardInterrupt:
        pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
