"""A flight session: the link, the bundled vehicle's process, identification, and the set-up
that follows the handshake.

:func:`open_session` is the one way a flight starts: it opens the link (``--connect URL``, or
a free loopback port with the bundled vehicle started on it, :class:`BundledVehicle`) and
returns a :class:`FlightSession`, which waits for the heartbeat and identifies the vehicle
(:meth:`FlightSession.identify`), configures it (:meth:`FlightSession.configure`, that is
:func:`configure_session`: the controller's vehicle parameters, read over the PARAM protocol
from the bundled vehicle or from the user's TOML for a real autopilot, the output mode and its
setpoint encoder, the message intervals at the control rate) and builds the bridge that flies
it (:meth:`FlightSession.bridge`). ``ucfas-mav fly``, ``bench --mavlink`` and the tests all go
through it. :meth:`FlightSession.record` records the session: its frames, the heartbeats the
autopilot believes, and the package's log lines (``logging``) until it closes.
"""

from __future__ import annotations

import contextlib
import logging
import math
import re
import select
import shlex
import signal
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from ucfas_mav.core.errors import UcfasError
from ucfas_mav.core.logs import AttachedHandler
from ucfas_mav.core.params import ParamsError, VehicleParams
from ucfas_mav.mavlink.arducopter_rate_inversion import (
    ARDUCOPTER_RATE_PARAMS,
    ArduCopterLoopModel,
    ArduCopterSetpointInverter,
    quad_x_torque_per_unit,
)
from ucfas_mav.mavlink.autopilot import Autopilot, Flavor, HandshakeError, VehicleIdentity, VehicleSetup
from ucfas_mav.mavlink.link import LinkError, MavLink, mavlink
from ucfas_mav.mavlink.rate_inversion import (
    PX4_RATE_PARAMS,
    PX4_ROTOR_FIELDS,
    RateLoopModel,
    RateSetpointInverter,
)
from ucfas_mav.mavlink.setpoints import OutputMode, RatesThrustEncoder, SetpointEncoder, ThrustTorqueEncoder

if TYPE_CHECKING:
    from ucfas_mav.log.recorder import Recorder

BUNDLED_REQUIRED = ("UCF_THR_MAX", "UCF_TRQ_MAX_X", "UCF_TRQ_MAX_Y", "UCF_TRQ_MAX_Z", "SIM_LOCKSTEP")
BUNDLED_MODEL = ("UCF_MASS", "UCF_IXX", "UCF_IYY", "UCF_IZZ", "UCF_GRAVITY")
#: The bundled vehicle's first line on standard output (``sim_vehicle/cli.py``) over UDP.
_LISTEN_RE = re.compile(r"^sim-vehicle: listening on udp ([\d.]+):(\d+), sending to ([\d.]+):(\d+)$")


#: Bound on rate setpoints sent to a PID rate loop [rad/s] (720 deg/s): the setpoint is the
#: loop's input, not the rate reached, and may lead the rate by more than the rate limits.
PID_RATE_SETPOINT_MAX_RADPS = (4.0 * math.pi, 4.0 * math.pi, 4.0 * math.pi)
#: PX4's default IMU_GYRO_RATEMAX [Hz] (``imu_gyro_parameters.yaml``), used when it is not reported.
PX4_GYRO_RATEMAX_HZ = 400.0
#: ArduCopter's default SCHED_LOOP_RATE [Hz] (``ArduCopter/Parameters.cpp``), used when it is not reported.
ARDUCOPTER_LOOP_RATE_HZ = 400.0


class SessionUsageError(UcfasError, ValueError):
    """The options cannot fly this vehicle (a usage error: the user must change them)."""


def px4_version(flight_sw_version: int | None) -> tuple[int, int, int] | None:
    """(major, minor, patch) of an AUTOPILOT_VERSION flight_sw_version (PX4: 0xMMmmpp<type>)."""
    if flight_sw_version is None or flight_sw_version <= 0:
        return None
    v = int(flight_sw_version)
    return ((v >> 24) & 0xFF, (v >> 16) & 0xFF, (v >> 8) & 0xFF)


def thrust_torque_refusal(ident: VehicleIdentity) -> str | None:
    """Why ``--output-mode thrust-torque`` cannot fly ``ident`` (None: it can).

    PX4 v1.14 and later accept SET_ACTUATOR_CONTROL_TARGET and do nothing with it (PX4 PR
    #20837 removed the actuator_controls interface); ArduPilot Copter has no handler for it.
    PX4 v1.13 and earlier act on it, but report no actuator scales the bridge could use.
    """
    if ident.bundled:
        return None
    if ident.flavor is Flavor.ARDUPILOT:
        return ("ArduPilot has no SET_ACTUATOR_CONTROL_TARGET handler: thrust-torque would not fly; "
                "use --output-mode rates-thrust")
    ver = px4_version(ident.flight_sw_version)
    if ver is None or ver[:2] >= (1, 14):
        shown = "" if ver is None else f" (this one is v{ver[0]}.{ver[1]}.{ver[2]})"
        return (f"PX4 v1.14 and later{shown} accept SET_ACTUATOR_CONTROL_TARGET and ignore it (the "
                "actuator_controls interface was removed): use --output-mode rates-thrust")
    return ("thrust-torque needs the bundled vehicle's actuator scales (UCF_THR_MAX, UCF_TRQ_MAX_*), "
            f"which PX4 v{ver[0]}.{ver[1]} does not report; use --output-mode rates-thrust")


def read_arducopter_rate_loop(
    ap: Autopilot, ident: VehicleIdentity, weight_n: float, hover: float,
    loop_rate_hz: float | None = None, geometry_m: tuple[float, float] | None = None,
) -> tuple[ArduCopterLoopModel | None, dict[str, float], str | None]:
    """ArduCopter's rate loop from its parameters, the parameters read, and why it is not modelled.

    ATC_RAT_{RLL,PIT,YAW}_{P,I,D,FF,IMAX,FLTT,FLTE,FLTD,SMAX} and INS_GYRO_FILTER (ArduCopter's
    defaults where missing), FRAME_CLASS / FRAME_TYPE (Quad-X only), the loop rate
    SCHED_LOOP_RATE (else ``loop_rate_hz``, else ArduCopter's default 400 Hz). ArduPilot has
    no parameter for the torque of a unit output: it comes from the hover throttle and the
    Quad-X geometry (``geometry_m``: arm length and k_m / k_f [m] from the vehicle's TOML; the
    bundled vehicle publishes its own as UCF_ARM_LEN / UCF_YAW_RATIO), see
    :mod:`ucfas_mav.mavlink.arducopter_rate_inversion`. None and a reason when a piece is missing.

    Raises:
        HandshakeError: the parameters are unusable.
    """
    got = ap.read_params((), optional=("FRAME_CLASS", "FRAME_TYPE"))
    frame = (int(got.get("FRAME_CLASS", 1)), int(got.get("FRAME_TYPE", 1)))
    if frame != (1, 1):
        return None, got, f"FRAME_CLASS {frame[0]} / FRAME_TYPE {frame[1]} is not Quad-X"
    if ident.bundled:
        geo = ap.read_params((), optional=("UCF_ARM_LEN", "UCF_YAW_RATIO"))
        got.update(geo)
        if geometry_m is None and len(geo) == 2:
            geometry_m = (geo["UCF_ARM_LEN"], geo["UCF_YAW_RATIO"])
    got.update(ap.read_params((), optional=("SCHED_LOOP_RATE",)))
    if geometry_m is None or min(geometry_m) <= 0.0:
        return None, got, "arm_length_m / yaw_moment_ratio_m unknown: give them in --config"
    got.update(ap.read_params((), optional=ARDUCOPTER_RATE_PARAMS))
    rate_hz = got.get("SCHED_LOOP_RATE", loop_rate_hz or ARDUCOPTER_LOOP_RATE_HZ)
    try:
        scale = quad_x_torque_per_unit(geometry_m[0], geometry_m[1], weight_n / (4.0 * hover))
        model = ArduCopterLoopModel.from_params(got, loop_rate_hz=rate_hz, torque_per_unit_nm=scale)
    except ValueError as exc:
        raise HandshakeError(f"cannot model the autopilot's rate loop: {exc}") from None
    return model, got, None


def read_rate_loop(ap: Autopilot, ident: VehicleIdentity, weight_n: float, hover: float,
                   loop_rate_hz: float | None = None) -> tuple[RateLoopModel | None, dict[str, float]]:
    """The PX4 rate loop from its parameters, and the parameters read (None: not modelled:
    not PX4 (see :func:`read_arducopter_rate_loop`), and PX4 without control-allocation
    parameters, v1.13 and earlier).

    PX4: MC_*RATE_*, MC_*_INT_LIM, MC_YAW_TQ_CUTOFF, IMU_GYRO_CUTOFF, IMU_DGYRO_CUTOFF (PX4's
    defaults where missing), CA_ROTOR_COUNT and CA_ROTOR{i}_PX/PY/KM/CT (required), the loop
    rate IMU_GYRO_RATEMAX (else ``loop_rate_hz``, else PX4's default 400 Hz).

    Raises:
        HandshakeError: the rotor geometry is missing or unusable.
    """
    if ident.flavor is not Flavor.PX4:
        return None, {}
    got = ap.read_params((), optional=("CA_ROTOR0_PX",))
    if "CA_ROTOR0_PX" not in got:
        # No control allocation parameters: PX4 v1.13 or earlier (mixer files). Its rate loop
        # is not modelled; the setpoints are those of an ideal loop.
        return None, got
    # The bundled vehicle runs its loop at its physics rate and has four rotors (it does not
    # declare the INT32 CA_ROTOR_COUNT / IMU_GYRO_RATEMAX): each missing optional read costs a timeout.
    if not ident.bundled:
        got.update(ap.read_params((), optional=("CA_ROTOR_COUNT", "IMU_GYRO_RATEMAX")))
    count = int(got.get("CA_ROTOR_COUNT", 4))
    if not 4 <= count <= 12:
        raise HandshakeError(f"CA_ROTOR_COUNT {count}: the rates-thrust conversion needs 4 to 12 rotors")
    rotor_names = [f"CA_ROTOR{i}_{f}" for i in range(count) for f in PX4_ROTOR_FIELDS]
    got.update(ap.read_params((), optional=(*PX4_RATE_PARAMS, *rotor_names[1:])))
    rate_hz = got.get("IMU_GYRO_RATEMAX", loop_rate_hz or PX4_GYRO_RATEMAX_HZ)
    try:
        model = RateLoopModel.from_px4_params(got, loop_rate_hz=rate_hz, weight_n=weight_n,
                                              hover_thrust=hover, rotor_count=count)
    except ValueError as exc:
        raise HandshakeError(f"cannot model the autopilot's rate loop: {exc}") from None
    return model, got


def _die_with_parent() -> None:
    """In the child before exec (Linux): SIGTERM when the bridge process dies, even by SIGKILL."""
    import ctypes

    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


class BundledVehicle:
    """``python -m sim_vehicle`` in a subprocess on free local ports (own session, so a
    Ctrl-C reaches only the bridge, which then commands LAND).

    Args:
        client_port: the UDP port the bridge listens on (the vehicle sends there).
        lockstep: start with ``--lockstep``.
        signing_key_file: passed as ``--signing-key``.
        extra_args: more ``sim_vehicle`` arguments.
        listen_timeout_s: wait up to this long for the vehicle's ``sim-vehicle: listening on``
            line and keep it (:attr:`listen_line`, the port it bound :attr:`bind_port`); None:
            do not wait (its standard output is discarded).

    Raises:
        LinkError: the process cannot be started, or it printed no listening line in time.
    """

    def __init__(
        self,
        client_port: int,
        *,
        lockstep: bool,
        signing_key_file: str | None = None,
        extra_args: tuple[str, ...] = (),
        listen_timeout_s: float | None = None,
    ) -> None:
        cmd = [
            sys.executable,
            "-m",
            "sim_vehicle",
            "--bind-host",
            "127.0.0.1",
            "--bind-port",
            "0",
            "--remote-host",
            "127.0.0.1",
            "--remote-port",
            str(client_port),
            "--quiet",
        ]
        if lockstep:
            cmd.append("--lockstep")
        if signing_key_file:
            cmd += ["--signing-key", signing_key_file]
        cmd += list(extra_args)
        self.command = cmd
        self.listen_line: str | None = None
        self.bind_port: int | None = None
        self._stderr = tempfile.TemporaryFile()  # noqa: SIM115 - closed in stop()
        try:
            self.proc = subprocess.Popen(
                cmd,
                stdin=subprocess.DEVNULL,
                stdout=subprocess.DEVNULL if listen_timeout_s is None else subprocess.PIPE,
                stderr=self._stderr,
                start_new_session=True,
                preexec_fn=_die_with_parent if sys.platform.startswith("linux") else None,
            )
        except OSError as exc:
            self._stderr.close()
            raise LinkError(f"cannot start the bundled vehicle ({shlex.join(cmd)}): {exc}") from exc
        if listen_timeout_s is not None:
            self._await_listening(listen_timeout_s)

    def _await_listening(self, timeout_s: float) -> None:
        out = self.proc.stdout
        assert out is not None
        ready, _, _ = select.select([out], [], [], timeout_s)
        line = out.readline().decode("utf-8", "replace").strip() if ready else ""
        m = _LISTEN_RE.match(line)
        if m is None:
            with contextlib.suppress(OSError, subprocess.SubprocessError):
                self.proc.kill()
                self.proc.wait(timeout_s)
            tail = self.stderr_tail()
            self.stop()
            raise LinkError(f"the bundled vehicle did not start: {line or 'no listening line'!r} {tail}")
        self.listen_line = line
        self.bind_port = int(m.group(2))

    def stderr_tail(self, lines: int = 5) -> str:
        """The last lines the vehicle wrote to stderr."""
        try:
            self._stderr.seek(0)
            text = self._stderr.read().decode("utf-8", "replace").strip().splitlines()
        except (OSError, ValueError):
            return ""
        return " | ".join(text[-lines:])

    def startup_failure(self) -> str | None:
        """A message if the vehicle process has already exited (before the handshake), else None."""
        code = self.proc.poll()
        if code is None:
            return None
        return f"the bundled vehicle exited with code {code}: {self.stderr_tail() or 'no output'}"

    def watchdog(self) -> str | None:
        """A message if the vehicle process has exited, else None."""
        code = self.proc.poll()
        if code is None:
            return None
        how = f"was killed by signal {-code}" if code < 0 else f"exited with code {code}"
        tail = self.stderr_tail(2)
        return f"the bundled vehicle {how} mid-flight" + (f" ({tail})" if tail and code > 0 else "")

    def stop(self, timeout_s: float = 5.0, *, sig: int = signal.SIGTERM) -> int | None:
        """Send ``sig`` (SIGTERM), then SIGKILL if it does not exit within ``timeout_s``; its exit
        code (idempotent)."""
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout_s)
        for f in (self._stderr, self.proc.stdout):
            if f is not None:
                with contextlib.suppress(OSError):
                    f.close()
        return self.proc.returncode


@dataclass(frozen=True, slots=True)
class Session:
    """What the bridge flies with, once the vehicle is identified and configured."""

    params: VehicleParams
    encoder: SetpointEncoder
    mode: OutputMode
    setup: VehicleSetup
    config_text: str | None
    #: What the user should know about how the session flies (warnings to print).
    notes: tuple[str, ...] = ()


def configure_session(
    ap: Autopilot,
    ident: VehicleIdentity,
    *,
    rate_hz: float,
    output_mode: str | None = None,
    user_params: VehicleParams | None = None,
    config_text: str | None = None,
    setpoint_delay_s: float = 0.0,
) -> Session:
    """Parameters, output mode, encoder and message intervals for the identified vehicle.

    Args:
        ap: the autopilot link, after the heartbeat.
        ident: the vehicle's identity (:meth:`Autopilot.identify`).
        rate_hz: control rate [Hz]; ATTITUDE and LOCAL_POSITION_NED are requested at it.
        output_mode: ``thrust-torque`` or ``rates-thrust``; None takes the vehicle's default.
        user_params: the controller's model from the user's TOML (required for a real
            autopilot; on the bundled vehicle it overrides the reported mass and inertia).
        config_text: that TOML's text, kept for the log.
        setpoint_delay_s: rates-thrust: from a state's measurement to its setpoint's arrival
            at the autopilot [s] (the link both ways), which the rate-loop model spans.

    Raises:
        SessionUsageError: the options cannot fly this vehicle.
        HandshakeError: the vehicle's answers are unusable.
    """
    period_us = round(1e6 / rate_hz)
    notes: list[str] = []
    if ident.bundled:
        vp = ap.read_params(BUNDLED_REQUIRED, optional=BUNDLED_MODEL)
        lockstep = vp["SIM_LOCKSTEP"] >= 0.5
        thr_max = vp["UCF_THR_MAX"]
        trq_max = (vp["UCF_TRQ_MAX_X"], vp["UCF_TRQ_MAX_Y"], vp["UCF_TRQ_MAX_Z"])
        hover_name = "MOT_THST_HOVER" if ident.flavor is Flavor.ARDUPILOT else "MPC_THR_HOVER"
        hover = ap.read_params((hover_name,))[hover_name]
        vp[hover_name] = hover
        if user_params is not None:
            mass, g, inertia = user_params.mass_kg, user_params.gravity_mps2, user_params.inertia_kgm2
        elif all(k in vp for k in BUNDLED_MODEL):
            mass, g = vp["UCF_MASS"], vp["UCF_GRAVITY"]
            inertia = (vp["UCF_IXX"], vp["UCF_IYY"], vp["UCF_IZZ"])
        else:
            raise HandshakeError("the bundled vehicle did not report UCF_MASS / UCF_I*; pass --config")
        try:
            params = VehicleParams(
                mass_kg=mass,
                gravity_mps2=g,
                inertia_kgm2=inertia,
                thrust_min_n=0.0,
                thrust_max_n=thr_max,
                torque_max_nm=trq_max,
                # the actuator knowledge the controller compensates comes from the user's TOML only
                motor_time_constant_s=user_params.motor_time_constant_s if user_params else 0.0,
                command_latency_s=user_params.command_latency_s if user_params else 0.0,
            )
        except ParamsError as exc:
            raise HandshakeError(f"the vehicle's parameters are unusable: {exc}") from None
        if ident.flavor is Flavor.ARDUPILOT:
            # The bundled vehicle as ArduCopter: no SET_ACTUATOR_CONTROL_TARGET handler, and
            # SET_ATTITUDE_TARGET thrust is a climb rate unless GUID_OPTIONS bit 3 is set.
            mode = OutputMode(output_mode or OutputMode.RATES_THRUST.value)
            if mode is OutputMode.THRUST_TORQUE:
                raise SessionUsageError(
                    "ArduPilot has no SET_ACTUATOR_CONTROL_TARGET handler: use --output-mode rates-thrust"
                )
            opts = ap.read_params(("GUID_OPTIONS",))
            vp.update(opts)
            if not int(opts["GUID_OPTIONS"]) & 8:
                raise HandshakeError(
                    "ArduPilot GUID_OPTIONS bit 3 is not set: SET_ATTITUDE_TARGET thrust would "
                    "mean climb rate; set GUID_OPTIONS |= 8 (thrust as thrust) and retry"
                )
        else:
            mode = OutputMode(output_mode or OutputMode.THRUST_TORQUE.value)
    else:
        lockstep = False
        if user_params is None:
            raise SessionUsageError(
                f"--config FILE.toml (mass, inertia, thrust and torque limits) is required to fly "
                f"{ident.flavor.value}: the bridge cannot read them from the autopilot"
            )
        params = user_params
        if ident.flavor is Flavor.PX4:
            vp = ap.read_params(("MPC_THR_HOVER",))
            hover = vp["MPC_THR_HOVER"]
        else:
            vp = ap.read_params(("MOT_THST_HOVER", "GUID_OPTIONS"))
            hover = vp["MOT_THST_HOVER"]
            if not int(vp["GUID_OPTIONS"]) & 8:
                raise HandshakeError(
                    "ArduPilot GUID_OPTIONS bit 3 is not set: SET_ATTITUDE_TARGET thrust would "
                    "mean climb rate; set GUID_OPTIONS |= 8 (thrust as thrust) and retry"
                )
        mode = OutputMode(output_mode or OutputMode.RATES_THRUST.value)
        refusal = thrust_torque_refusal(ident)
        if mode is OutputMode.THRUST_TORQUE and refusal is not None:
            raise SessionUsageError(refusal)
        thr_max, trq_max = params.thrust_max_n, params.torque_max_nm
    if lockstep and period_us < 1000:
        raise SessionUsageError("lockstep runs at most 1000 Hz (time_boot_ms has millisecond resolution)")
    if not 0.0 < hover < 1.0:
        raise HandshakeError(f"vehicle hover thrust {hover} is not in (0, 1)")
    encoder: SetpointEncoder
    if mode is OutputMode.THRUST_TORQUE:
        encoder = ThrustTorqueEncoder(thr_max, trq_max, params.weight_n)
    else:
        ideal = False
        if ident.bundled:
            extra = ap.read_params((), optional=("SIM_RATE_IDEAL", "SIM_PHYS_RATE"))
            vp.update(extra)
            ideal = extra.get("SIM_RATE_IDEAL", 0.0) >= 0.5
        inverter: RateSetpointInverter | None = None
        if not ideal and ident.flavor is Flavor.ARDUPILOT:
            geometry = None
            if user_params is not None and user_params.arm_length_m > 0.0:
                geometry = (user_params.arm_length_m, user_params.yaw_moment_ratio_m)
            ac_model, loop_params, why = read_arducopter_rate_loop(
                ap, ident, params.weight_n, hover, vp.get("SIM_PHYS_RATE"), geometry
            )
            vp.update(loop_params)
            if ac_model is not None:
                inverter = ArduCopterSetpointInverter(
                    ac_model, params.inertia_kgm2, PID_RATE_SETPOINT_MAX_RADPS
                )
            else:
                notes.append(f"ArduCopter's rate loop is not modelled ({why}): sending ideal-loop rates")
        elif not ideal:
            model, loop_params = read_rate_loop(ap, ident, params.weight_n, hover, vp.get("SIM_PHYS_RATE"))
            vp.update(loop_params)
            if model is not None:
                inverter = RateSetpointInverter(model, params.inertia_kgm2, PID_RATE_SETPOINT_MAX_RADPS)
        if inverter is None:
            encoder = RatesThrustEncoder(
                params.mass_kg, params.gravity_mps2, params.inertia_kgm2, hover, period_us * 1e-6
            )
        else:
            encoder = RatesThrustEncoder(
                params.mass_kg, params.gravity_mps2, params.inertia_kgm2, hover, period_us * 1e-6,
                rate_max_radps=PID_RATE_SETPOINT_MAX_RADPS, inverter=inverter,
                setpoint_delay_s=setpoint_delay_s,
            )
    ap.set_message_interval(mavlink.MAVLINK_MSG_ID_ATTITUDE, period_us, name="ATTITUDE")
    ap.set_message_interval(mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, period_us, name="LOCAL_POSITION_NED")
    if ident.bundled:  # ground truth for the metrics, at the state's times
        ap.set_message_interval(mavlink.MAVLINK_MSG_ID_ODOMETRY, period_us, name="ODOMETRY (ground truth)")
    setup = VehicleSetup(identity=ident, params=dict(vp), lockstep=lockstep, period_us=period_us)
    return Session(params, encoder, mode, setup, config_text, tuple(notes))


class FlightSession:
    """One flight's link, the bundled vehicle's process (if started) and the autopilot.

    Made by :func:`open_session`; a context manager that closes the link and stops the
    vehicle (:meth:`close`). In order: :meth:`record` if wanted, then :meth:`identify`,
    :meth:`configure`, :meth:`bridge` and ``run()`` it.

    Attributes:
        link: the open MAVLink connection.
        vehicle: the bundled vehicle's process, or None for ``--connect``.
        autopilot: the vehicle side of the link (identity, status, commands, parameters).
        url: the connection string (for the bundled vehicle, the loopback port it sends to).
        identity: set by :meth:`identify`; session: set by :meth:`configure`.
    """

    def __init__(self, link: MavLink, vehicle: BundledVehicle | None, url: str) -> None:
        self.link = link
        self.vehicle = vehicle
        self.url = url
        self.autopilot = Autopilot(link)
        self.identity: VehicleIdentity | None = None
        self.session: Session | None = None
        self._log_records: AttachedHandler | None = None

    def record(self, recorder: Recorder) -> None:
        """Record the session into ``recorder`` from now on: every frame of the link (its tap),
        the heartbeats the autopilot believes, and the package's log records at INFO and above
        (a :class:`~ucfas_mav.log.recorder.RecorderLogHandler` on the package logger, removed
        by :meth:`close`)."""
        from ucfas_mav.log.recorder import RecorderLogHandler

        self.link.tap = recorder.frame
        self.autopilot.on_believed = recorder.heartbeat
        if self._log_records is not None:
            self._log_records.detach()
        self._log_records = AttachedHandler(RecorderLogHandler(recorder), logging.INFO)

    def identify(self, heartbeat_timeout_s: float = 10.0) -> VehicleIdentity:
        """Wait for the vehicle's heartbeat (ending early if the bundled vehicle's process exits)
        and identify it (:meth:`Autopilot.identify`).

        Raises:
            HandshakeError: no heartbeat, the vehicle process died, or an unsupported autopilot.
        """
        abort = self.vehicle.startup_failure if self.vehicle is not None else None
        _, _, hb = self.autopilot.wait_heartbeat(heartbeat_timeout_s, abort=abort)
        self.identity = self.autopilot.identify(hb)
        return self.identity

    def configure(self, **options: Any) -> Session:
        """:func:`configure_session` for the identified vehicle (keyword arguments as there)."""
        if self.identity is None:
            raise HandshakeError("configure() before identify(): the vehicle is not identified")
        self.session = configure_session(self.autopilot, self.identity, **options)
        return self.session

    def bridge(self, controller: Any, reference: Any, config: Any = None, **options: Any) -> Any:
        """The :class:`~ucfas_mav.flight.bridge.Bridge` that flies this session (``options``:
        ``record_step``, ``progress``; the bundled vehicle's process is its watchdog).
        """
        from ucfas_mav.flight.bridge import Bridge

        s = self.session
        if s is None:
            raise HandshakeError("bridge() before configure(): the session is not set up")
        watchdog = self.vehicle.watchdog if self.vehicle is not None else None
        return Bridge(self.autopilot, s.setup, controller, s.params, s.encoder, reference, config,
                      watchdog=watchdog, **options)

    def close(self) -> None:
        """Stop recording the log lines, close the link and stop the bundled vehicle (idempotent)."""
        if self._log_records is not None:
            self._log_records.detach()
            self._log_records = None
        self.link.close()
        if self.vehicle is not None:
            self.vehicle.stop()

    def __enter__(self) -> FlightSession:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def open_session(
    connect: str | None = None,
    *,
    signing_key: bytes | None = None,
    signing_key_file: str | None = None,
    lockstep: bool = True,
    vehicle_args: tuple[str, ...] = (),
) -> FlightSession:
    """Open a flight session: the link to ``connect``, or to the bundled vehicle started here.

    Args:
        connect: a pymavlink connection string of an external vehicle; None starts the bundled
            vehicle (``python -m sim_vehicle``) sending to a free loopback port. Its first
            frames wait in the socket until the session reads them, so a tap set before
            :meth:`FlightSession.identify` sees every frame.
        signing_key: the MAVLink 2 signing key (32 bytes), or None.
        signing_key_file: the same key's file, passed to the bundled vehicle.
        lockstep: the bundled vehicle runs in lockstep (else in real time).
        vehicle_args: more ``sim_vehicle`` arguments (``--profile``, ``--config``, link options).

    Raises:
        LinkError: the link cannot be opened or the vehicle cannot be started.
    """
    if connect:
        link = MavLink(connect, signing_key=signing_key)
        return FlightSession(link, None, connect)
    link = MavLink("udpin:127.0.0.1:0", signing_key=signing_key)
    try:
        vehicle = BundledVehicle(link.local_port or 0, lockstep=lockstep, signing_key_file=signing_key_file,
                                 extra_args=vehicle_args)
    except BaseException:
        link.close()
        raise
    return FlightSession(link, vehicle, f"udpin:127.0.0.1:{link.local_port}")
