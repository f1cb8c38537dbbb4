"""Every key expression of a deployment, under ``amod/<fleet>/``."""

import re

_FLEET = re.compile(r"^[A-Za-z0-9_.-]+$")


class Keys:
    """The keys of the deployment named ``fleet`` (proto/src/keys.rs)."""

    def __init__(self, fleet: str):
        if not _FLEET.match(fleet):
            raise ValueError(
                f"invalid fleet name {fleet!r}: only ASCII letters, digits, '-', '_' and '.' are allowed"
            )
        self.prefix = f"amod/{fleet}"

    def clock(self) -> str:
        return f"{self.prefix}/clock"

    def region_vehicles(self, region: int) -> str:
        return f"{self.prefix}/region/{region}/vehicles"

    def requests(self) -> str:
        return f"{self.prefix}/requests"

    def region_report(self, region: int) -> str:
        return f"{self.prefix}/region/{region}/report"

    def forecast(self) -> str:
        return f"{self.prefix}/forecast"

    def plan(self) -> str:
        return f"{self.prefix}/plan"

    def region_targets(self, region: int) -> str:
        return f"{self.prefix}/region/{region}/targets"

    def all_region_targets(self) -> str:
        return f"{self.prefix}/region/*/targets"

    def lp_targets(self) -> str:
        return f"{self.prefix}/lp/targets"

    def all_rejections(self) -> str:
        return f"{self.prefix}/rejections/*/*"

    def alive(self, role: str, ident: str) -> str:
        return f"{self.prefix}/alive/{role}/{ident}"

    def all_alive(self, role: str) -> str:
        return f"{self.prefix}/alive/{role}/*"

    def region_of(self, key: str) -> int | None:
        """The region index of a ``region/<r>/...`` key, else None."""
        rest = key.removeprefix(self.prefix + "/region/")
        if rest == key:
            return None
        head = rest.split("/", 1)[0]
        return int(head) if head.isdigit() else None
