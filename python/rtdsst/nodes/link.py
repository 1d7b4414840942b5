"""Link node: the lab's shaking table through its controller, in the emulator's place on the bus.

Step k: wait for command k (as the emulator does), send it to the controller in one
datagram and publish the controller's sample of step k as measurement k
(:class:`rtdsst.link.UdpLink`; the datagrams: ``bridge/datagram.md``). The command
passes the table governor before it leaves the PC (stroke, velocity, acceleration):
what the controller receives is within the limits whatever the compensator sent.

Clocks (``[table.link] clock``): ``rtdsst``: the soil paces the loop and the controller
answers each command within ``reply_window`` of a period, else the last sample is held
(counted, and a run of more than ``hold_limit`` holds ends the test); ``controller``:
the controller paces, each of its samples releases the next step, and the soil waits
for no deadline of its own (:attr:`rtdsst.config.schema.LinkSpec.paces_loop`).

Dry run (``armed = false``, or ``rtdsst-up --dry-run``): everything runs and the
sensors are read, but the command sent is zero; at the end the sensor check prints
each channel's bias, RMS noise and range. An armed test first runs the same check with
the table at rest and refuses to arm (exit 2, before START) when a channel is dead,
saturated or NaN.

Safety: every sample is checked by the emulator's guard
(:class:`rtdsst.safety.guard.TableGuard`, :meth:`~rtdsst.safety.guard.TableGuard.for_lab_table`):
a command the governor changed is counted by the limit it met and aborts with
``limits.on_limit = "abort"``; the payload force beyond ``limits.force`` (base shear)
is an interlock that stops the test in any mode; a non-finite or out-of-bound sample
is a divergence. A controller silent for ``silence_periods`` periods, a tripped
controller or its own watchdog taking over stop the test too, naming the link. The
safe stop ramps the commanded motion to rest through the link (the guard's plan: the
governor's limits and the settle time of the identified G in ``[table]``, the
governor still in the path), then tells the controller the test is over.
"""

from __future__ import annotations

import sys
import time
from contextlib import nullcontext

import numpy as np

from rtdsst.nodes.runner import LoopNode
from rtdsst.rt.clock import epoch_to_monotonic_ns
from rtdsst.rt.settings import above_the_chain
from rtdsst.safety.faults import Fault
from rtdsst.safety.guard import TableGuard

#: After the sensor check, the controller must be quiet this long beyond the ramp-down time before step 0.
END_QUIET_MARGIN_S = 0.1
#: Runs of the sensor check before the node refuses to arm (a run ended by a fault is run again).
SENSOR_CHECK_ATTEMPTS = 3


class LinkNode(LoopNode):
    name = "link"
    extra_outputs = ("ramp",)

    def build(self, config) -> None:
        from rtdsst.link import UdpLink

        spec = config.table.link
        self.config = config
        self.link = UdpLink.for_test(config, self.step_ns * 1e-9).open()
        self.realtime = config.loop.mode == "realtime"
        self.lockstep = not self.realtime or spec.paces_loop  # wait for each sample as long as the link allows
        self.guard = TableGuard.for_lab_table(config, self.step_ns * 1e-9, self.link.shaper.governor)
        # lockstep: a sample is waited for up to half the silence limit, then held (a lost datagram never comes)
        self.lockstep_wait_ns = spec.silence_periods * self.step_ns // 2
        width = self.link.row.size  # the run's measurement: its specimen's DOFs
        self.traces = {"measurement": width}
        self.ramp_rows = np.zeros((0, width))
        self.ramp_info = {}
        self.sensor_check = None
        self.sensor_check_restarts = 0
        if self.link.armed:  # the table at rest first: a dead, saturated or NaN channel never arms
            placed = self.realtime and self.realtime_settings
            if placed:
                # the check is paced at the loop's rate: it runs placed as the test will (no model to
                # build here, which is why the others apply the settings only when their session opens)
                self._apply_realtime(config)
            try:
                # above the chain meanwhile: the other nodes start on the critical core at their
                # priorities (their sessions open there), which held the check off for 50-220 ms
                with above_the_chain(config.realtime, self.name) if placed else nullcontext():
                    self.sensor_check = self._check_sensors(config)
            except BaseException:  # refused to arm: the node never runs, so its socket closes here
                self.link.close()
                raise
        self.dry_samples = None if self.link.armed else []

    def _apply_realtime(self, config) -> None:
        import warnings

        from rtdsst.rt.settings import RealtimeSettingWarning, apply_realtime

        with warnings.catch_warnings():  # what is not permitted is said once, when the session opens
            warnings.simplefilter("ignore", RealtimeSettingWarning)
            apply_realtime(config.realtime, self.name)

    def _check_sensors(self, config):
        """The sensor check with the table at rest, run to its end (at most :data:`SENSOR_CHECK_ATTEMPTS` times).

        A loaded host can stall it past the controller's own watchdog, which then ramps
        and waits for a new step 0: the check ends by the fault, and is run again from
        step 0. Returns the check; raises :class:`rtdsst.link.SensorCheckError` (exit 2,
        nothing moved) on a bad channel, or when no attempt ran to its end.
        """
        from rtdsst.link import SensorCheckError, run_sensor_check

        faults = []
        for _attempt in range(SENSOR_CHECK_ATTEMPTS):
            # lockstep: each reply is waited for as a step's is (a loaded host answers late, not never)
            check, record = run_sensor_check(self.link, pace=self.realtime,
                                             timeout=None if self.realtime else self.lockstep_wait_ns * 1e-9)
            # the check was a test of its own: end it, and let the controller come to rest before step 0
            self.link.end_test(len(record.command), quiet_s=config.limits.ramp_down + END_QUIET_MARGIN_S)
            self.link.reset()
            if not record.fault:
                break
            faults.append(record.fault)
            print(f"link: the sensor check stopped after {record.steps} of {self.link.spec.sensor_check_samples} "
                  f"samples ({record.fault}); again from step 0", file=sys.stderr, flush=True)
        print(check.table(), file=sys.stderr, flush=True)
        if len(faults) == SENSOR_CHECK_ATTEMPTS:
            raise SensorCheckError(f"sensor check: refusing to arm: it never ran to its end in "
                                   f"{SENSOR_CHECK_ATTEMPTS} attempts (last: {faults[-1]})")
        check.require_ok()
        self.sensor_check_restarts = len(faults)
        return check

    def start(self, n_steps: int) -> None:
        super().start(n_steps)
        self.n_steps = n_steps
        # the silence limit counts from the test's start, t0 (START comes a few hundred ms before it)
        self.link.last_heard_ns = max(time.monotonic_ns(), epoch_to_monotonic_ns(self.io.t0_ns))

    def step(self, k: int) -> None:
        io = self.io
        cmd = io.receive("command", k)
        io.mark_input(k)
        slip = io.account(k, cmd.slip)
        deadline = time.monotonic_ns() + self.lockstep_wait_ns if self.lockstep else None
        row = self.link.exchange(k, cmd.values[0], deadline)
        if row is None:  # no usable sample in time: the last one is held (the link counts the run)
            io.counts["held"] += 1
            io.counts["late"] += 1
        out = self.trace["measurement"][k]
        out[:] = self.link.row
        values = out.tolist()
        shaper = self.link.shaper
        self.guard.check(k, shaper.requested, shaper.acceleration, values)
        io.publish("measurement", k, k * self.step_ns, values, slip)
        self._keep_dry_sample(k)
        if k == self.n_steps - 1:
            self.link.close(final_step=k + 1)

    def _keep_dry_sample(self, k: int) -> None:
        if self.dry_samples is not None and self.link.channels_step == k:
            dec = self.link.decoder
            self.dry_samples.append((np.array(dec.raw, dtype=float), np.array(dec.physical, dtype=float)))

    def safe_stop(self, fault: Fault) -> None:
        io = self.io
        k0 = io.counts["steps"]
        limits = self.config.limits
        _event(io, f"link: ramp-down over {limits.ramp_down:g} s through the controller at {self.link.peer} "
               f"({fault.describe()})", "warning", k0)
        start_ns = time.time_ns()

        def publish(j: int, row) -> None:
            io.publish("ramp", k0 + j, (k0 + j) * self.step_ns, row.tolist())
            io.publish_status()

        rows = self.link.ramp_down(k0, limits.ramp_down, self.guard, pace=self.realtime, on_sample=publish)
        self.link.close(final_step=k0 + len(rows))
        x, v, a = self.link.shaper.state()
        self.ramp_rows = rows
        self.ramp_info = dict(cause=fault.cause.name.lower(), reason=fault.describe(), node=fault.node or "link",
                              start_step=k0, samples=len(rows), duration_s=len(rows) * self.step_ns * 1e-9,
                              start_ns=start_ns, end_ns=time.time_ns(), commanded_end_state=[x, v, a])
        _event(io, f"link: commanded motion at rest after {len(rows) * self.step_ns * 1e-9:g} s (x = {x:.4g} m, "
               f"v = {v:.3g} m/s, a = {a:.3g} m/s^2); the controller was told the test is over", "warning",
               k0 + len(rows))

    def stats(self) -> dict:
        out = dict(self.guard.counts(), link=self.link.counters.as_dict(), peer=self.link.peer,
                   armed=self.link.armed, clock=self.link.spec.clock)
        if self.ramp_info:
            out["ramp"] = self.ramp_info
        if self.sensor_check is not None:
            out["sensor_check"] = dict(self.sensor_check.as_dict(), restarts=self.sensor_check_restarts)
        if self.dry_samples:
            out["dry_run"] = self._dry_run_check().as_dict()
        return out

    def _dry_run_check(self):
        """The sensor check of the dry run's samples (printed at the end: the table never moved)."""
        from rtdsst.link.sensor_check import check_channels

        raw = np.array([r for r, _p in self.dry_samples])
        phys = np.array([p for _r, p in self.dry_samples])
        check = check_channels(self.link.decoder, raw, phys, np.ones(len(raw), dtype=bool))
        print(check.table(), file=sys.stderr, flush=True)
        return check

    def arrays(self) -> dict:
        return {"ramp": self.ramp_rows}


def _event(io, text: str, level: str, step: int) -> None:
    try:
        io.event(text, level, step)
    except Exception:  # a closing session must not hide the safe stop
        pass


NODE = LinkNode
