"""The acoustic message and what each receiver makes of it.

Every control period each vehicle sends one message of ``MESSAGE_SIZE`` numbers; the HOV's also
carries its broadcast. The layout has one definition here (``MessageField``); the channel
(``disturbances.AcousticChannel``) moves whole messages, and the observations and the expert's
per-receiver views read them through these names only.

=====================  ======  ========================================================
field                  slice   content
=====================  ======  ========================================================
``position``           0:3     the sender's measured hand position p_j [m]
``velocity``           3:6     its measured hand velocity ṗ_j [m/s]
``tracking_error``     6:9     HOV only: e_t = p_t − p_n [m] (zeros from escorts)
``desired_velocity``   9:12    HOV only: v_d = v_t + k_t e_t [m/s]
``acceleration``       12:15   HOV only: its measured hand acceleration [m/s²] (NaN before
                               its IMU has one period)
``scale``              15:18   HOV only: the formation's scale s, ṡ, s̈ [1, 1/s, 1/s²], from
                               which a receiver rebuilds d = s d°, ḋ = ṡ d°
=====================  ======  ========================================================

Everything the escorts' law needs from the HOV thus travels over the link, with the same
delay and loss as the neighbours' positions; only the waypoint's velocity and acceleration
(the planner's, slowly varying) are shared undelayed.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ..guidance.guidance import ExpertInput

Array = np.ndarray

__all__ = ["MessageField", "MESSAGE_SIZE", "compose_messages", "Received", "ReceiverViews", "receiver_views"]


class MessageField:
    """Named slices of a message's last axis."""

    POSITION = slice(0, 3)
    VELOCITY = slice(3, 6)
    TRACKING_ERROR = slice(6, 9)
    DESIRED_VELOCITY = slice(9, 12)
    #: the HOV's broadcast (e_t, v_d) as one block
    BROADCAST = slice(6, 12)
    ACCELERATION = slice(12, 15)
    SCALE = slice(15, 18)


MESSAGE_SIZE = 18


def compose_messages(
    position: Array,
    velocity: Array,
    hov: int,
    tracking_error: Array,
    desired_velocity: Array,
    acceleration: Array | None = None,
    scale: Array | None = None,
) -> Array:
    """This period's messages (B, n, ``MESSAGE_SIZE``) from measured (B, n, 3) hand positions and
    velocities and the HOV's (B, 3) broadcast, acceleration and (B, 3) scale (s, ṡ, s̈);
    vehicle ``hov`` carries the broadcast. Missing HOV fields are sent as NaN."""
    message = np.zeros(position.shape[:2] + (MESSAGE_SIZE,))
    message[..., MessageField.POSITION] = position
    message[..., MessageField.VELOCITY] = velocity
    message[:, hov, MessageField.TRACKING_ERROR] = tracking_error
    message[:, hov, MessageField.DESIRED_VELOCITY] = desired_velocity
    message[:, hov, MessageField.ACCELERATION] = np.nan if acceleration is None else acceleration
    message[:, hov, MessageField.SCALE] = np.nan if scale is None else scale
    return message


@dataclass(eq=False)
class Received:
    """What every receiver holds of every sender after the channel this period.

    Attributes:
        held: (B, n, n, ``MESSAGE_SIZE``): receiver i's last message from sender j (zeros where
            none ever arrived); a vehicle always holds its own fresh message.
        arrived: (B, n, n) whether that message arrived this period.
        ever: (B, n, n) whether any message from that sender has arrived since the reset.
        age: (B, n, n) control periods since the held message was sent (messages carry their
            send time); 0 on the diagonal.
    """

    held: Array
    arrived: Array
    ever: Array
    age: Array

    def field(self, name: slice) -> Array:
        """One ``MessageField`` of every held message, (B, n, n, width)."""
        return self.held[..., name]


@dataclass(eq=False)
class ReceiverViews:
    """Every controlled vehicle's own view of the scene behind the acoustic link.

    Attributes:
        input: an ``ExpertInput`` of B·R rows, row b·R + r being receiver r's view of scene b:
            its own measurements fresh, every other vehicle's hand position and velocity as last
            received — extrapolated to now by the message's age (dead reckoning) when asked —,
            the waypoint as the HOV's (extrapolated) position plus its broadcast e_t.
            The HOV's acceleration and the formation's scale (hence d, ḋ) come from its held
            message too (the scale extrapolated by its age); only the waypoint's derivatives are
            not delayed (slowly varying; a simplification).
        complete: (B, R) whether receiver r has heard from every vehicle at least once; before
            that its view would need invented values (``policy.PerReceiverPolicy`` leaves it idle).
    """

    input: ExpertInput
    complete: Array


def receiver_views(
    fresh: ExpertInput,
    received: Received,
    receivers: int,
    hov: int,
    control_dt: float,
    extrapolate: bool = True,
    nominal_distances: Array | None = None,
) -> ReceiverViews:
    """The views of receivers 0..R−1 (the controlled vehicles) from this period's ``received``
    messages; ``fresh`` is the centralised input (B rows) whose undelayed fields they share.
    With ``nominal_distances`` d° (l,) the desired distances are rebuilt from the HOV's held
    scale; without, they are shared undelayed."""
    R = int(receivers)
    B, n = fresh.hand_position.shape[:2]
    rcv = np.arange(R)
    view = received.held[:, rcv]  # (B, R, n, MESSAGE_SIZE)

    def per_receiver(a: Array | None) -> Array | None:
        return None if a is None else np.repeat(a, R, axis=0)

    hov_message = view[:, :, hov]
    waypoint = hov_message[..., MessageField.POSITION] + hov_message[..., MessageField.TRACKING_ERROR]
    inp = dataclasses.replace(
        fresh, **{f.name: per_receiver(getattr(fresh, f.name)) for f in dataclasses.fields(fresh)}
    )
    position, velocity = view[..., MessageField.POSITION], view[..., MessageField.VELOCITY]
    inp.message_age = (received.age[:, rcv] * control_dt).reshape(B * R, n)
    age = received.age[:, rcv][..., None] * control_dt if extrapolate else np.zeros((B, R, n, 1))
    if extrapolate:
        position = position + age * velocity
        waypoint = waypoint + age[:, :, hov] * hov_message[..., MessageField.VELOCITY]
    accel = hov_message[..., MessageField.ACCELERATION].reshape(B * R, 3)
    inp.target_accel = None if np.all(np.isnan(accel)) else accel
    if nominal_distances is not None:
        s, sd, sdd = np.moveaxis(hov_message[..., MessageField.SCALE], -1, 0)  # each (B, R)
        a = age[:, :, hov, 0]
        s, sd = s + a * sd + 0.5 * a * a * sdd, sd + a * sdd
        known = np.isfinite(s) & np.all(received.ever[:, rcv], axis=-1)
        d0 = np.asarray(nominal_distances)
        s, sd, sdd = (np.where(known, x, y)[..., None] for x, y in ((s, 1.0), (sd, 0.0), (sdd, 0.0)))
        inp.distance = (s * d0).reshape(B * R, -1)
        inp.distance_rate = (sd * d0).reshape(B * R, -1)
        inp.dv_rate = ((sd**2 + s * sdd) * d0**2).reshape(B * R, -1)
    inp.hand_position = position.reshape(B * R, n, 3)
    inp.hand_velocity = velocity.reshape(B * R, n, 3)
    inp.waypoint = waypoint.reshape(B * R, 3)
    return ReceiverViews(input=inp, complete=np.all(received.ever[:, rcv], axis=-1))
