"""The severity index: one number per offense, so risk is "expected harm", not a raw count.

Both cities are mapped onto NIBRS offense codes (Seattle publishes them; DC's nine
MPD labels are mapped to their NIBRS equivalents), and each NIBRS code has a
severity on a 0-10 scale, an ``offense_group`` shared by both cities, and the
flags ``is_violent`` / ``is_property``. The scale and its reasons are in
``docs/severity.md``; the table below is the single source of truth.

An offense that is not in the table is *unknown*: the ingest quarantines it
(reason ``unknown_offense``) rather than guessing a weight.
"""

from __future__ import annotations

import re
from dataclasses import dataclass


@dataclass(frozen=True)
class Offense:
    """One NIBRS offense: its label, group, severity and flags."""

    code: str
    label: str
    group: str
    severity: float
    is_violent: bool
    is_property: bool
    implies_weapon: bool = False  # the offense is defined by a weapon (ADW, weapon law)


def _o(
    code: str,
    label: str,
    group: str,
    severity: float,
    violent: bool = False,
    prop: bool = False,
    weapon: bool = False,
) -> Offense:
    return Offense(code, label, group, severity, violent, prop, weapon)


# NIBRS Group A and B offenses (FBI NIBRS User Manual), with the severity index.
NIBRS: dict[str, Offense] = {
    o.code: o
    for o in [
        # Homicide: the highest harm.
        _o("09A", "Murder & Nonnegligent Manslaughter", "homicide", 10.0, violent=True),
        _o("09B", "Negligent Manslaughter", "homicide", 8.0, violent=True),
        # Justifiable homicide is recorded but is not a crime: kept, weighs nothing.
        _o("09C", "Justifiable Homicide", "not_a_crime", 0.0),
        # Sex offenses: next to homicide.
        _o("11A", "Rape", "sex_offense", 9.5, violent=True),
        _o("11B", "Sodomy", "sex_offense", 9.5, violent=True),
        _o("11C", "Sexual Assault With An Object", "sex_offense", 9.5, violent=True),
        _o("11D", "Fondling", "sex_offense", 7.0, violent=True),
        _o("36A", "Incest", "sex_offense", 6.0),
        _o("36B", "Statutory Rape", "sex_offense", 7.0),
        _o("64A", "Human Trafficking, Commercial Sex Acts", "human_trafficking", 9.0, violent=True),
        _o(
            "64B",
            "Human Trafficking, Involuntary Servitude",
            "human_trafficking",
            9.0,
            violent=True,
        ),
        _o("100", "Kidnapping/Abduction", "kidnapping", 8.5, violent=True),
        # Violence with a weapon or against property by force.
        _o("13A", "Aggravated Assault", "assault", 8.0, violent=True, weapon=True),
        _o("120", "Robbery", "robbery", 7.5, violent=True, prop=True),
        _o("200", "Arson", "arson", 6.5, prop=True),
        _o("13B", "Simple Assault", "assault", 4.5, violent=True),
        _o("13C", "Intimidation", "assault", 3.5, violent=True),
        _o("210", "Extortion/Blackmail", "extortion", 4.0, prop=True),
        _o("220", "Burglary/Breaking & Entering", "burglary", 5.0, prop=True),
        _o("240", "Motor Vehicle Theft", "motor_vehicle_theft", 4.0, prop=True),
        # Larceny: contact thefts above stealth thefts; petty theft lowest.
        _o("23B", "Purse-snatching", "theft", 3.0, prop=True),
        _o("23A", "Pocket-picking", "theft", 2.5, prop=True),
        _o("23D", "Theft From Building", "theft", 2.0, prop=True),
        _o("23F", "Theft From Motor Vehicle", "theft", 2.0, prop=True),
        _o("23H", "All Other Larceny", "theft", 2.0, prop=True),
        _o("23G", "Theft of Motor Vehicle Parts or Accessories", "theft", 1.5, prop=True),
        _o("23C", "Shoplifting", "theft", 1.0, prop=True),
        _o("23E", "Theft From Coin-Operated Machine or Device", "theft", 1.0, prop=True),
        # Other property and financial offenses.
        _o("250", "Counterfeiting/Forgery", "fraud", 2.0, prop=True),
        _o("26A", "False Pretenses/Swindle/Confidence Game", "fraud", 2.0, prop=True),
        _o("26B", "Credit Card/Automated Teller Machine Fraud", "fraud", 2.0, prop=True),
        _o("26C", "Impersonation", "fraud", 2.0, prop=True),
        _o("26D", "Welfare Fraud", "fraud", 2.0, prop=True),
        _o("26E", "Wire Fraud", "fraud", 2.0, prop=True),
        _o("26F", "Identity Theft", "fraud", 2.0, prop=True),
        _o("26G", "Hacking/Computer Invasion", "fraud", 2.0, prop=True),
        _o("26H", "Money Laundering", "fraud", 2.0, prop=True),
        _o("270", "Embezzlement", "fraud", 2.0, prop=True),
        _o("280", "Stolen Property Offenses", "stolen_property", 2.0, prop=True),
        _o("290", "Destruction/Damage/Vandalism of Property", "vandalism", 2.0, prop=True),
        _o("510", "Bribery", "fraud", 2.0, prop=True),
        # Crimes against society.
        _o("520", "Weapon Law Violations", "weapon_law", 3.5, weapon=True),
        _o("35A", "Drug/Narcotic Violations", "drug", 2.0),
        _o("35B", "Drug Equipment Violations", "drug", 1.0),
        _o("370", "Pornography/Obscene Material", "pornography", 4.0),
        _o("39A", "Betting/Wagering", "gambling", 1.0),
        _o("39B", "Operating/Promoting/Assisting Gambling", "gambling", 1.0),
        _o("39C", "Gambling Equipment Violations", "gambling", 1.0),
        _o("39D", "Sports Tampering", "gambling", 1.0),
        _o("40A", "Prostitution", "prostitution", 1.5),
        _o("40B", "Assisting or Promoting Prostitution", "prostitution", 3.0),
        _o("40C", "Purchasing Prostitution", "prostitution", 1.5),
        _o("720", "Animal Cruelty", "animal_cruelty", 2.0),
        # Group B (arrest-only offenses in NIBRS; SPD records them as offenses).
        _o("90A", "Bad Checks", "fraud", 1.0, prop=True),
        _o("90B", "Curfew/Loitering/Vagrancy Violations", "public_order", 1.0),
        _o("90C", "Disorderly Conduct", "public_order", 1.5),
        _o("90D", "Driving Under the Influence", "dui", 3.0),
        _o("90E", "Drunkenness", "public_order", 1.0),
        _o("90F", "Family Offenses, Nonviolent", "family", 2.0),
        _o("90G", "Liquor Law Violations", "public_order", 1.0),
        _o("90H", "Peeping Tom", "public_order", 2.0),
        _o("90I", "Runaway", "public_order", 1.0),
        _o("90J", "Trespass of Real Property", "trespass", 1.5),
        _o("90Z", "All Other Offenses", "other", 1.5),
    ]
}

# DC MPD's nine OFFENSE labels -> the NIBRS code they correspond to.
DC_OFFENSE_TO_NIBRS: dict[str, str] = {
    "HOMICIDE": "09A",
    "SEX ABUSE": "11A",  # DC Code first/second-degree sexual abuse
    "ASSAULT W/DANGEROUS WEAPON": "13A",
    "ROBBERY": "120",
    "ARSON": "200",
    "BURGLARY": "220",
    "MOTOR VEHICLE THEFT": "240",
    "THEFT F/AUTO": "23F",
    "THEFT/OTHER": "23H",
}

# Spellings seen in re-exports of the MPD files, normalised to the labels above.
_DC_ALIASES = {
    "ASSAULT WITH DANGEROUS WEAPON": "ASSAULT W/DANGEROUS WEAPON",
    "ASSAULT W/ DANGEROUS WEAPON": "ASSAULT W/DANGEROUS WEAPON",
    "ADW": "ASSAULT W/DANGEROUS WEAPON",
    "THEFT FROM AUTO": "THEFT F/AUTO",
    "THEFT F/ AUTO": "THEFT F/AUTO",
    "THEFT OTHER": "THEFT/OTHER",
    "THEFT / OTHER": "THEFT/OTHER",
    "SEXUAL ABUSE": "SEX ABUSE",
    "MOTOR VEHICLE THEFT ": "MOTOR VEHICLE THEFT",
}

_SPACES = re.compile(r"\s+")


def normalise_dc_label(label: str) -> str:
    """Upper-case, single spaces, known aliases folded (``'Theft F/Auto '`` -> ``THEFT F/AUTO``)."""
    key = _SPACES.sub(" ", label.strip().upper())
    return _DC_ALIASES.get(key, key)


def normalise_nibrs_code(code: str) -> str:
    """``'13a'`` -> ``13A``; numeric codes keep their 3 digits (``'90'`` is not padded)."""
    return code.strip().upper()


def dc_nibrs_code(label: str) -> str | None:
    """The NIBRS code of a DC MPD OFFENSE label, or None when unknown."""
    return DC_OFFENSE_TO_NIBRS.get(normalise_dc_label(label))


def offense(code: str) -> Offense | None:
    """The table entry of a NIBRS code, or None when unknown."""
    return NIBRS.get(normalise_nibrs_code(code))
