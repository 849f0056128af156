"""A policy class missing ``plan`` and ``version``: the registry must refuse it."""


class Incomplete:
    name = "incomplete"

    def reset(self, scenario) -> None:
        pass
