"""The paper's benchmark domains as Gymnasium environments. They know nothing of FALCON."""


def register_environments() -> None:
    """Register ``flfalcon/...`` ids with Gymnasium; safe to call more than once."""
