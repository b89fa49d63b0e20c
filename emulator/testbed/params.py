"""``--params FILE`` of ``fcemu run`` and ``fcemu fly``: the settings the emulated EEPROM holds.

Information: FILE is a settings file (``protocol.settings_file``; what ``fcgs params
save`` writes), giving all the fields of the settings block or some. The block the
firmware boots from is the factory settings of the controller flown
(``firmware.eeprom.defaults``) with the file's fields put in; it is checked with the
firmware's own ``firmware.eeprom.validate`` before the run (a block the firmware
would refuse at boot is refused here, with its reason), and programmed into the
EEPROM before power-on (``Rig(eeprom_image=...)``), so the firmware boots from a
valid image (no "factory defaults" warning, hardware-error byte 1 bit 0 clear) and flies
these settings.

Controller: ``ada_controller`` and ``ada_enable`` say which law the firmware flies
(:func:`controller_of`); a file that sets them chooses the controller, and one that
contradicts an explicit ``--controller`` is refused. Likewise ``law`` (``--law``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from emulator.testbed.flight.backend import CONTROLLER_FACTORY
from firmware import eeprom as fw_eeprom
from firmware.law.laws import LAW_NAMES
from protocol.settings_file import FIELDS, SettingsFileError, read_settings_file


class ParamsError(ValueError):
    """A ``--params`` file that cannot be used (one line, naming the file and the field)."""


@dataclass(frozen=True)
class Params:
    """The settings of a ``--params`` file, merged and checked."""

    path: Path
    values: dict[str, int]
    """The whole block the EEPROM holds (every field of ``protocol.messages.Settings``)."""
    changed: dict[str, int]
    """The fields whose values differ from the factory settings they were put into."""

    @property
    def controller(self) -> str:
        """The controller these settings fly (:func:`controller_of`)."""
        return controller_of(self.values)

    def image(self) -> bytes:
        """The EEPROM image of the block (magic, block, CRC: ``firmware.eeprom.make_image``)."""
        return fw_eeprom.make_image(fw_eeprom.Settings(self.values))


def controller_of(values: dict[str, int]) -> str:
    """``baseline`` (``ada_controller`` 0), ``adaptive`` (1, ``ada_enable`` 1) or
    ``adaptive-frozen`` (1, ``ada_enable`` 0): the law a block flies."""
    if values["ada_controller"] == 0:
        return "baseline"
    return "adaptive" if values["ada_enable"] else "adaptive-frozen"


def load(path: Path, controller: str = "baseline", law: str = "hexamac") -> Params:
    """The settings of ``path`` put into the factory settings of ``controller`` and
    ``law`` (``firmware.law.laws.LAW_NAMES``), checked with ``firmware.eeprom.validate``;
    :class:`ParamsError` with the firmware's reason."""
    try:
        given = read_settings_file(path, limits=False)
    except SettingsFileError as exc:
        raise ParamsError(str(exc)) from None
    base = fw_eeprom.defaults(CONTROLLER_FACTORY[controller], LAW_NAMES.index(law)).as_dict()
    values = {**base, **given}
    field, reason = fw_eeprom.validate(values)
    if field != fw_eeprom.FIELD_NONE:
        name = FIELDS[field]
        raise ParamsError(f"{path}: the firmware refuses {name} = {values[name]}: {reason}")
    changed = {n: values[n] for n in FIELDS if values[n] != base[n]}
    return Params(Path(path), values, changed)
