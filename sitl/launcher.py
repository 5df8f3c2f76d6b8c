"""The full stack of a scenario on one machine, from one command.

Starts the mock PX4 autopilot (or uses running PX4 SITL instances), the simulated world and
one ``flightsw agent`` process per vehicle, all talking over Zenoh on loopback and MAVLink on
PX4's ports; acts as the ground station (waits until every vehicle is airborne, then sends
``start``); shows live progress; on Ctrl-C lands everything and stops every process. A run
directory holds the effective scenario, each process's log, each agent's flight log, the
result JSON and the plots.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import signal
import subprocess
import sys
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Literal

from flightsw.core.config import Scenario
from flightsw.errors import UsageError
from flightsw.log_files import agent_logs
from flightsw.peer_bus import GroundStation
from flightsw.px4_ports import SHARED_FROM, agent_url, api_port, local_port
from flightsw.scenario_file import write_scenario_json
from flightsw.zenoh_config import Participants, endpoint, loopback_settings, open_session
from sitl.faults import LinkFaults, StreamFaults, TcpRelay, UdpRelay
from sitl.figures import Run, render_all
from sitl.free_ports import free_tcp_block, free_udp_block
from sitl.log_metrics import merge_into_result
from sitl.progress import Progress
from sitl.world import WorldWatcher

log = logging.getLogger(__name__)

Backend = Literal["mock", "px4"]
START_LEAD_S = 2.0
"""The start command names a moment this far ahead, so every agent hears it in time."""


@dataclass(frozen=True)
class StackOptions:
    scenario: Scenario
    out_dir: Path
    backend: Backend = "mock"
    mavlink_base_port: int = 14540
    mavlink_local_base_port: int = 14580
    """Where vehicle 1's autopilot listens (PX4's 14580 + i): agents of vehicles 11 and up
    connect there, since the instances above 9 share one API port (:mod:`flightsw.px4_ports`)."""
    gcs_port: int = 14550
    zenoh_port: int = 7447
    zenoh_config: Path | None = None
    airborne_timeout_s: float = 120.0
    kill_agent_at_s: tuple[int, float] | None = None
    """Fault injection: SIGKILL agent ``id`` at mission time ``t`` (tests and demos)."""
    mavlink_faults: LinkFaults | None = None
    """Fault injection: every vehicle's API link through a :class:`sitl.faults.UdpRelay`
    with these faults (mock backend, up to 10 vehicles)."""
    freeze_agent_at_s: tuple[int, float, float] | None = None
    """Fault injection: SIGSTOP agent ``id`` at mission time ``t`` and SIGCONT it ``s``
    seconds later (a hang, not a death)."""
    gnss_loss_at_s: tuple[int, float] | None = None
    """Fault injection: vehicle ``id``'s GNSS receiver fails at mission time ``t``
    (``MAV_CMD_INJECT_FAILURE`` from a ground station on the GCS port, ``SYS_FAILURE_EN`` set
    first, as on PX4 SITL); its autopilot dead-reckons, then takes its failsafe."""
    zenoh_faults: StreamFaults | None = None
    """Fault injection: every Zenoh link between two agents through a
    :class:`sitl.faults.TcpRelay` with this latency and jitter (loopback default only)."""
    zenoh_partition_at_s: tuple[float, float] | None = None
    """With :attr:`zenoh_faults`: at mission time ``t`` the links between the last agent and
    the others stall for ``s`` seconds (a partition of the swarm), then move again."""
    zenoh_stall_at_s: tuple[float, float] | None = None
    """With :attr:`zenoh_faults`: at mission time ``t`` every link between agents stalls for
    ``s`` seconds (up, but nothing moves), then moves again."""
    zenoh_reset_at_s: float | None = None
    """With :attr:`zenoh_faults`: at mission time ``t`` every link between agents is reset."""
    restart_autopilot_at_s: float | None = None
    """Fault injection: the mock autopilot's process killed (SIGKILL) at mission time ``t``
    and started again: every vehicle boots again, disarmed on the ground at its spawn point,
    as a PX4 SITL restarted in flight (its log: ``logs/mock-restarted.log``)."""
    clock_skew_s: tuple[int, float] | None = None
    """Fault injection: agent ``id``'s wall clock runs ``s`` seconds ahead (behind when
    negative) of the rest of the stack's."""
    extra_agent_args: tuple[str, ...] = ()

    @classmethod
    def on_free_ports(cls, scenario: Scenario, out_dir: Path, **extra) -> StackOptions:
        """Options whose MAVLink (API, ground station, local) and Zenoh ports are free now,
        for stacks started side by side on one machine (tests, benchmarks)."""
        n = scenario.swarm.size
        udp = free_udp_block(2 * n + 1)
        return cls(
            scenario=scenario,
            out_dir=out_dir,
            mavlink_base_port=udp,
            gcs_port=udp + n,
            mavlink_local_base_port=udp + n + 1,
            zenoh_port=free_tcp_block(n + 4),
            **extra,
        )


@dataclass
class Proc:
    name: str
    popen: subprocess.Popen
    log_path: Path
    expected_exit: bool = False

    def alive(self) -> bool:
        return self.popen.poll() is None

    def stop(self, sig: int = signal.SIGINT, timeout_s: float = 10.0) -> int | None:
        if self.alive():
            with contextlib.suppress(ProcessLookupError):
                self.popen.send_signal(sig)
            try:
                self.popen.wait(timeout_s)
            except subprocess.TimeoutExpired:
                log.warning("%s did not stop within %.0f s: killed", self.name, timeout_s)
                self.popen.kill()
                self.popen.wait(5.0)
        return self.popen.returncode


def _last_error(log_path: Path) -> str:
    """The last ERROR or CRITICAL line of a process's log, else its last line of text (a
    traceback's exception, without the frames an exception group draws round it)."""
    try:
        text = log_path.read_text(errors="replace")
    except OSError as exc:
        return f"no log ({exc.strerror})"
    lines = [ln.strip().lstrip("|+ ").strip() for ln in text.splitlines()]
    lines = [ln for ln in lines if ln.strip("-+| ")]
    errors = [ln for ln in lines if " ERROR " in ln or " CRITICAL " in ln]
    return (errors or lines or ["(empty log)"])[-1]


@dataclass
class StackResult:
    exit_codes: dict[str, int | None] = field(default_factory=dict)
    metrics: dict | None = None
    failure: str = ""
    faults: list[tuple[str, float]] = field(default_factory=list)
    """Faults injected, with the wall clock (Unix seconds) of each."""
    link_counters: dict[int, dict[str, dict[str, int]]] = field(default_factory=dict)
    """Per vehicle, what the MAVLink fault relay did in each direction."""

    @property
    def ok(self) -> bool:
        crashed = [n for n, c in self.exit_codes.items() if c not in (0, None)]
        return (
            not self.failure
            and not crashed
            and bool(self.metrics)
            and bool(self.metrics.get("completed"))
        )


class Stack:
    def __init__(self, options: StackOptions) -> None:
        self.options = options
        self.scenario = options.scenario
        self.n = options.scenario.swarm.size
        self.out = options.out_dir
        self.procs: dict[str, Proc] = {}
        self.zenoh_relays: dict[tuple[int, int], TcpRelay] = {}
        """The relayed Zenoh links between agents (lower id, higher id)."""
        self._mock_args: list[str] = []
        self.result_path = self.out / "result.json"
        self.relays: dict[int, UdpRelay] = {}
        self.scenario_path = self.out / "scenario.json"

    # ------------------------------------------------------------ processes
    def _spawn(self, name: str, args: list[str]) -> Proc:
        logs = self.out / "logs"
        logs.mkdir(parents=True, exist_ok=True)
        log_path = logs / f"{name}.log"
        with open(log_path, "wb") as out:
            popen = subprocess.Popen(
                [sys.executable, "-m", "flightsw", *args],
                stdout=out,
                stderr=subprocess.STDOUT,
                env=dict(os.environ, PYTHONUNBUFFERED="1"),
                start_new_session=True,  # Ctrl-C reaches the launcher only; it stops them
            )
        proc = Proc(name, popen, log_path)
        self.procs[name] = proc
        return proc

    def _zenoh_args(self) -> list[str]:
        opts = self.options
        args = ["--zenoh-port", str(opts.zenoh_port)]
        if opts.zenoh_config is not None:
            args += ["--zenoh-config", str(opts.zenoh_config)]
        return args

    def start(self) -> None:
        opts = self.options
        self.out.mkdir(parents=True, exist_ok=True)
        write_scenario_json(self.scenario, self.scenario_path)
        scenario = str(self.scenario_path)
        autopilot_sends_to = opts.mavlink_base_port
        if opts.mavlink_faults is not None:
            autopilot_sends_to = self._start_relays(opts.mavlink_faults)
        if opts.backend == "mock":
            self._mock_args = [
                "mock-autopilot", "--scenario", scenario,
                "--base-port", str(autopilot_sends_to),
                "--local-base-port", str(opts.mavlink_local_base_port),
                "--gcs-port", str(opts.gcs_port),
                *self._zenoh_args(),
            ]  # fmt: skip
            self._spawn("mock", self._mock_args)
        self._spawn(
            "world",
            ["world", scenario, "--backend", opts.backend, "--json", str(self.result_path),
             "--out", str(self.out), *self._zenoh_args()],
        )  # fmt: skip
        for vid in range(1, self.n + 1):
            self._spawn(
                f"agent{vid}",
                ["agent", "--id", str(vid), "--config", scenario,
                 "--connect",
                 agent_url(vid - 1, opts.mavlink_base_port, opts.mavlink_local_base_port),
                 "--log-dir", str(self.out / "agents"), *self._agent_zenoh_args(vid),
                 *self._skew_args(vid), *opts.extra_agent_args],
            )  # fmt: skip

    def _agent_zenoh_args(self, vid: int) -> list[str]:
        """Agent ``vid``'s Zenoh arguments: the run's, or with :attr:`StackOptions.zenoh_faults`
        a config file of its own whose links to lower-numbered agents (the ones it dials)
        go through a relay each."""
        opts = self.options
        if opts.zenoh_faults is None:
            return self._zenoh_args()
        if opts.zenoh_config is not None:
            raise UsageError("Zenoh link faults need the loopback default, not --zenoh-config")
        peers = Participants(self.n).all
        settings = loopback_settings(vid, opts.zenoh_port, peers)
        # Not a participant's port: the agents started after this one bind theirs later.
        taken = {opts.zenoh_port + p for p in peers}
        for other in range(1, vid):
            relay = TcpRelay(free_tcp_block(1, avoid=taken), opts.zenoh_port + other,
                             replace(opts.zenoh_faults, seed=opts.zenoh_faults.seed * 1000
                                     + 31 * vid + other))  # fmt: skip
            relay.start()
            self.zenoh_relays[(other, vid)] = relay
            direct = endpoint(opts.zenoh_port, other)
            relayed = f"tcp/127.0.0.1:{relay.port}"
            settings["connect"]["endpoints"] = [
                relayed if e == direct else e for e in settings["connect"]["endpoints"]
            ]
        path = self.out / "zenoh" / f"agent{vid}.json5"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(settings, indent=2))
        return ["--zenoh-config", str(path)]

    def _partition(self, seconds: float) -> None:
        """Stall every relayed link between the last agent and the others."""
        for (a, b), relay in self.zenoh_relays.items():
            if self.n in (a, b):
                relay.stall(seconds)

    def _skew_args(self, vid: int) -> list[str]:
        skew = self.options.clock_skew_s
        return ["--clock-skew-s", repr(skew[1])] if skew and skew[0] == vid else []

    def _start_relays(self, faults: LinkFaults) -> int:
        """One relay per vehicle between the autopilot and its agent; returns the base port
        the autopilot sends to instead of the agents' own."""
        opts = self.options
        if opts.backend != "mock" or self.n > SHARED_FROM + 1:
            raise UsageError(
                f"MAVLink faults: the mock backend and up to {SHARED_FROM + 1} vehicles "
                f"(got {opts.backend}, {self.n})"
            )
        # Not the agents', the ground station's or the autopilots' own ports, which their
        # processes bind only once started.
        taken = {opts.gcs_port}
        for i in range(self.n):
            taken |= {api_port(i, opts.mavlink_base_port),
                      local_port(i, opts.mavlink_local_base_port)}  # fmt: skip
        base = free_udp_block(self.n, avoid=taken)
        for vid in range(1, self.n + 1):
            seeded = replace(faults, seed=faults.seed * 1000 + vid)
            relay = UdpRelay(base + vid - 1, api_port(vid - 1, opts.mavlink_base_port), seeded)
            relay.start()
            self.relays[vid] = relay
        return base

    def agents(self) -> list[Proc]:
        return [self.procs[f"agent{vid}"] for vid in range(1, self.n + 1)]

    def crashed(self) -> list[str]:
        return [
            p.name
            for p in self.procs.values()
            if not p.alive() and p.popen.returncode != 0 and not p.expected_exit
        ]

    def _exited_early(self, crashed: list[str]) -> str:
        """Which processes exited early, each with the last error its log gives."""
        whys = [f"{name}: {_last_error(self.procs[name].log_path)}" for name in crashed]
        return f"process exited early: {'; '.join(whys)} (see {self.out}/logs/)"

    # ------------------------------------------------------------ the run
    def run(self, progress: Progress) -> StackResult:
        opts = self.options
        result = StackResult()
        session = open_session(
            participant=self.n + 3,
            swarm_size=self.n,
            base_port=opts.zenoh_port,
            config_file=opts.zenoh_config,
        )
        gcs = GroundStation(session, self.scenario.name)
        world = WorldWatcher(session, self.scenario.name)
        earlier = agent_logs(self.out / "agents")
        try:
            self.start()
            result.failure = self._fly(gcs, world, progress, result.faults)
        except KeyboardInterrupt:
            progress.say("interrupted: landing every vehicle")
            result.failure = "interrupted"
            self._land_all(gcs, world, progress)
        finally:
            self._stop_all()
            world.close()
            gcs.close()
            session.close()
        result.exit_codes = {name: p.popen.returncode for name, p in self.procs.items()}
        for relay in self.zenoh_relays.values():
            relay.close()
        for vid, relay in self.relays.items():
            relay.close()
            result.link_counters[vid] = {
                "to_agent": asdict(relay.to_agent.counters),
                "to_autopilot": asdict(relay.to_autopilot.counters),
            }
        if self.result_path.exists():
            logs = sorted(agent_logs(self.out / "agents") - earlier)
            result.metrics = merge_into_result(self.result_path, logs)
            self._figures(progress)
        return result

    def _figures(self, progress: Progress) -> None:
        if not (self.out / "series.npz").exists():
            return
        try:
            render_all([Run.load(self.out)], self.out / "figures")
        except Exception as exc:  # plots are a convenience; the result is already written
            progress.say(f"figures not written: {exc}")

    def _fly(
        self,
        gcs: GroundStation,
        world: WorldWatcher,
        progress: Progress,
        faults: list[tuple[str, float]],
    ) -> str:
        opts = self.options
        deadline = time.monotonic() + opts.airborne_timeout_s
        while True:
            statuses = gcs.statuses()
            progress.update(None, statuses, "taking off")
            if crashed := self.crashed():
                self._land_all(gcs, world, progress)
                return self._exited_early(crashed)
            failed = [s for s in statuses.values() if s.stage == "failed"]
            if failed:
                self._land_all(gcs, world, progress)
                return f"vehicle {failed[0].sender_id}: {failed[0].detail}"
            if len(statuses) == self.n and all(s.stage == "airborne" for s in statuses.values()):
                break
            if time.monotonic() > deadline:
                self._land_all(gcs, world, progress)
                return f"not every vehicle airborne within {opts.airborne_timeout_s:g} s"
            time.sleep(0.25)  # display refresh
        epoch = time.time() + START_LEAD_S
        gcs.send("start", epoch_unix_s=epoch)
        progress.say(f"every vehicle airborne: start at {time.strftime('%H:%M:%S')}")
        limit = self.scenario.mission.time_limit_s + 120.0
        killed = False
        gnss_lost = False
        restarted = False
        partitioned = stalled = reset = False
        frozen: Proc | None = None
        resumed = False
        world_proc = self.procs["world"]
        while world_proc.alive() or any(a.alive() for a in self.agents()):
            t_s = time.time() - epoch
            if opts.kill_agent_at_s and not killed and t_s >= opts.kill_agent_at_s[1]:
                victim = self.procs[f"agent{opts.kill_agent_at_s[0]}"]
                victim.expected_exit = True
                victim.popen.kill()
                killed = True
                faults.append((f"{victim.name} killed", time.time()))
                progress.say(f"t={t_s:.1f} s: killed {victim.name} (SIGKILL)")
            split = opts.zenoh_partition_at_s
            if split is not None and not partitioned and t_s >= split[0]:
                partitioned = True
                self._partition(split[1])
                faults.append(("partitioned", time.time()))
                progress.say(f"t={t_s:.1f} s: agent {self.n} cut off for {split[1]:g} s")
            stall = opts.zenoh_stall_at_s
            if stall is not None and not stalled and t_s >= stall[0]:
                stalled = True
                for relay in self.zenoh_relays.values():
                    relay.stall(stall[1])
                faults.append(("links stalled", time.time()))
                progress.say(f"t={t_s:.1f} s: every agent link stalled for {stall[1]:g} s")
            reset_at = opts.zenoh_reset_at_s
            if reset_at is not None and not reset and t_s >= reset_at:
                reset = True
                for relay in self.zenoh_relays.values():
                    relay.reset()
                faults.append(("links reset", time.time()))
                progress.say(f"t={t_s:.1f} s: every agent link reset")
            restart_at_s = opts.restart_autopilot_at_s
            if restart_at_s is not None and not restarted and t_s >= restart_at_s:
                restarted = True
                self._restart_mock()
                faults.append(("autopilot restarted", time.time()))
                progress.say(f"t={t_s:.1f} s: restarted the mock autopilot (SIGKILL)")
            if opts.gnss_loss_at_s and not gnss_lost and t_s >= opts.gnss_loss_at_s[1]:
                vid = opts.gnss_loss_at_s[0]
                gnss_lost = True
                faults.append((f"vehicle{vid} GNSS lost", self._fail_gnss(vid)))
                progress.say(f"t={t_s:.1f} s: vehicle {vid}'s GNSS failed")
            if opts.freeze_agent_at_s and not resumed:
                vid, at_s, for_s = opts.freeze_agent_at_s
                if frozen is None and t_s >= at_s:
                    frozen = self.procs[f"agent{vid}"]
                    frozen.popen.send_signal(signal.SIGSTOP)
                    faults.append((f"{frozen.name} stopped", time.time()))
                    progress.say(f"t={t_s:.1f} s: stopped {frozen.name} (SIGSTOP)")
                elif frozen is not None and t_s >= at_s + for_s:
                    frozen.popen.send_signal(signal.SIGCONT)
                    resumed = True
                    faults.append((f"{frozen.name} resumed", time.time()))
                    progress.say(f"t={t_s:.1f} s: resumed {frozen.name} (SIGCONT)")
            statuses = gcs.statuses()
            progress.update(world.latest(), statuses)
            if crashed := self.crashed():
                self._land_all(gcs, world, progress)
                return self._exited_early(crashed)
            refused = [s for s in statuses.values() if s.detail.startswith("start refused")]
            if refused and t_s > START_LEAD_S:
                # The swarm would hold in form-up for that vehicle forever.
                self._land_all(gcs, world, progress)
                return f"vehicle {refused[0].sender_id}: {refused[0].detail}"
            if not world_proc.alive():
                # The mission is over (or the world gave up): whoever still flies lands.
                if any(a.alive() for a in self.agents()):
                    self._land_all(gcs, world, progress)
                break
            if t_s > limit:
                self._land_all(gcs, world, progress)
                return f"no result within {limit:g} s of mission time"
            time.sleep(0.25)  # display refresh
        return ""

    def _restart_mock(self) -> None:
        old = self.procs["mock"]
        old.expected_exit = True
        old.popen.kill()
        old.popen.wait(5.0)
        self._spawn("mock-restarted", self._mock_args)

    def _fail_gnss(self, vid: int) -> float:
        """Inject a GNSS failure into vehicle ``vid`` as a ground station would; returns when
        (Unix s) the command was sent."""
        from pymavlink.dialects.v20 import common as mav

        from sitl.gcs_link import GcsLink

        try:
            link = GcsLink(self.options.gcs_port)
        except OSError as exc:
            raise UsageError(
                f"GNSS failure injection needs the GCS port {self.options.gcs_port}: {exc} "
                "(close the ground station that holds it)"
            ) from None
        try:
            link.wait_vehicle(vid)
            if link.set_param(vid, "SYS_FAILURE_EN", 1, mav.MAV_PARAM_TYPE_INT32) != 1:
                raise UsageError(f"vehicle {vid} did not take SYS_FAILURE_EN = 1")
            sent = time.time()
            ack = link.command(vid, mav.MAV_CMD_INJECT_FAILURE, mav.FAILURE_UNIT_SENSOR_GPS,
                               mav.FAILURE_TYPE_OFF, 0)  # fmt: skip
            if ack.result != mav.MAV_RESULT_ACCEPTED:
                raise UsageError(f"vehicle {vid} refused the GNSS failure (result {ack.result})")
            return sent
        finally:
            link.close()

    def _land_all(self, gcs: GroundStation, world: WorldWatcher, progress: Progress) -> None:
        """Tell every agent to land and wait up to a minute for them to exit."""
        with contextlib.suppress(Exception):
            gcs.send("land")
        end = time.monotonic() + 60.0
        while any(a.alive() for a in self.agents()) and time.monotonic() < end:
            with contextlib.suppress(Exception):
                progress.update(world.latest(), gcs.statuses(), "landing")
            time.sleep(0.25)  # display refresh

    def _stop_all(self) -> None:
        order = [
            *(p for n, p in self.procs.items() if n.startswith("agent")),
            *(self.procs[n] for n in ("world", "mock", "mock-restarted") if n in self.procs),
        ]
        for proc in order:
            if proc.alive():  # one stopped by a fault injection would not see the signal
                with contextlib.suppress(ProcessLookupError):
                    proc.popen.send_signal(signal.SIGCONT)
            proc.stop(signal.SIGTERM if proc.name.startswith("agent") else signal.SIGINT)


def run_stack(options: StackOptions) -> StackResult:
    if options.backend not in ("mock", "px4"):
        raise UsageError(f"--backend {options.backend!r}: allowed 'mock', 'px4'")
    stack = Stack(options)
    with Progress(f"{options.scenario.name} ({options.scenario.swarm.size} drones)",
                  stack.n) as progress:  # fmt: skip
        return stack.run(progress)
