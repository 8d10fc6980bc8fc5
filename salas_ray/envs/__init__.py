"""SALAS environments (filled in by the envs work)."""


def register_envs() -> None:
    """Register every SALAS env with Gymnasium and Ray (idempotent)."""
