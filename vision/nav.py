"""Transit speeds over the serial link: the 'n' request, confirmed by the FlightCtrl's 'N'.

Information: the position controller's transit speeds (eq. 2.35) are the vision
computer's to set (docs/protocol.md, 'n' NavRequest). :class:`NavSpeeds` is the sender
both vision computers use (``vision.computer`` and the flight runner's truth stand-in):
give it the wanted speeds (:meth:`NavSpeeds.want`), offer it the time with
:meth:`NavSpeeds.due` and it returns an 'n' frame when one should go out: at once when
the wanted speeds differ from the ones the FlightCtrl confirmed, again every
:data:`RESEND_S` until an 'N' (:meth:`NavSpeeds.on_status`) reports them in effect.
Nothing is sent while the wanted speeds are the FlightCtrl's power-up values (0 / 0 =
the law's defaults) and unconfirmed ones were never asked for, so a flight without
transit speeds sends no 'n' at all.

Units: mm/s on the wire (u16; 0 = the law's default), m/s in :meth:`NavSpeeds.want_m_s`.
"""

from __future__ import annotations

from dataclasses import dataclass

from protocol.framing import ADDR_FC
from protocol.messages import build_frame

RESEND_S = 0.5
"""An unconfirmed 'n' is sent again after this long, s (an 'N' answer takes one frame
of 14 bytes, 2.4 ms, behind at most the FlightCtrl's answer queue)."""


@dataclass
class NavSpeeds:
    """The transit speeds wanted and the ones the FlightCtrl confirmed, mm/s."""

    wanted: tuple[int, int] = (0, 0)
    confirmed: tuple[int, int] = (0, 0)
    """What the FlightCtrl reported last ('N'); (0, 0) at its power-up."""
    last_sent_s: float | None = None
    last_sent: tuple[int, int] | None = None
    sent: int = 0

    def want(self, xy_mm_s: int, z_mm_s: int) -> None:
        """Ask for ``xy_mm_s`` / ``z_mm_s`` (0 = the law's default)."""
        self.wanted = (int(xy_mm_s), int(z_mm_s))

    def want_m_s(self, xy_m_s: float | None, z_m_s: float | None) -> None:
        """The same in m/s; None = the law's default."""
        self.want(
            0 if xy_m_s is None else round(xy_m_s * 1000.0),
            0 if z_m_s is None else round(z_m_s * 1000.0),
        )

    def on_status(self, xy_mm_s: int, z_mm_s: int) -> None:
        """An 'N' from the FlightCtrl: the speeds in effect."""
        self.confirmed = (int(xy_mm_s), int(z_mm_s))

    def due(self, t_s: float) -> bytes:
        """An 'n' frame if one should go out at ``t_s`` (s), else b''."""
        if self.wanted == self.confirmed:
            return b""
        if (
            self.last_sent == self.wanted
            and self.last_sent_s is not None
            and t_s - self.last_sent_s < RESEND_S
        ):
            return b""
        self.last_sent_s = t_s
        self.last_sent = self.wanted
        self.sent += 1
        return build_frame(
            "n", address=ADDR_FC, transit_xy_mm_s=self.wanted[0], transit_z_mm_s=self.wanted[1]
        )
