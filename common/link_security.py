"""Encrypted and authenticated zenoh links: TLS certificates and user/password credentials.

Across machines a coordinator, a router and workers can talk over ``tls/HOST:PORT`` endpoints
instead of ``tcp/``, and require that whoever connects gives a user name and password. One
:class:`LinkSecurity` describes one process's side; :meth:`LinkSecurity.settings` turns it into
zenoh configuration (``transport/link/tls/*``, ``transport/auth/usrpwd/*``):

- ``ca``: the certificate (PEM) of the authority that signed the other side's certificate; a
  side that connects to a ``tls/`` endpoint checks the listener's certificate against it, and
  that the certificate names the address it connects to;
- ``cert`` and ``key``: this side's certificate and private key (PEM), needed to listen on a
  ``tls/`` endpoint;
- ``user`` and ``password_file`` (its first line is the password): the credentials this side
  gives when it connects;
- ``users_file``: ``user:password`` lines; when given, a session that connects to this side's
  listeners without one of these pairs is refused.

Local workers that ``stamp solve`` and ``stamp serve`` start connect with the coordinator's own
``ca``, ``user`` and ``password_file`` (:meth:`LinkSecurity.worker_arguments`).

Plain data and file checks only: no zenoh import.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path


class LinkSecurityError(ValueError):
    """A security option that cannot work (the message names the option and the file)."""


@dataclass(frozen=True)
class LinkSecurity:
    """One process's TLS files and credentials (see the module docstring); all optional."""

    ca: str | None = None
    cert: str | None = None
    key: str | None = None
    user: str | None = None
    password_file: str | None = None
    users_file: str | None = None

    def check(self, listen: Sequence[str] = (), connect: Sequence[str] = ()) -> None:
        """:class:`LinkSecurityError` for a file that cannot be read, options that come only in
        pairs, or a ``tls/`` endpoint to listen on without a certificate."""
        for option, path in (("--tls-ca", self.ca), ("--tls-cert", self.cert),
                             ("--tls-key", self.key), ("--password-file", self.password_file),
                             ("--users-file", self.users_file)):
            if path is not None:
                _read(option, path)
        if (self.cert is None) != (self.key is None):
            raise LinkSecurityError("--tls-cert and --tls-key go together")
        if (self.user is None) != (self.password_file is None):
            raise LinkSecurityError("--user and --password-file go together")
        if self.user is not None and (not self.user or ":" in self.user):
            raise LinkSecurityError(f"--user {self.user!r}: a user name is non-empty, without ':'")
        if self.password_file is not None and not self.password():
            raise LinkSecurityError(f"--password-file {self.password_file}: the first line is "
                                    "empty")
        if self.users_file is not None:
            _check_users(self.users_file)
        tls_listen = [e for e in listen if e.startswith("tls/")]
        if tls_listen and self.cert is None:
            raise LinkSecurityError(f"listening on {tls_listen[0]} needs --tls-cert and "
                                    "--tls-key")
        del connect  # connecting to tls/ works without --tls-ca when a public authority signs

    def password(self) -> str:
        """The first line of ``password_file`` (``""`` without one)."""
        if self.password_file is None:
            return ""
        lines = _read("--password-file", self.password_file).splitlines()
        return lines[0].strip() if lines else ""

    def settings(self) -> dict[str, object]:
        """The zenoh configuration entries (key path: value) of these options."""
        out: dict[str, object] = {}
        if self.ca is not None:
            out["transport/link/tls/root_ca_certificate"] = str(Path(self.ca).resolve())
        if self.cert is not None and self.key is not None:
            out["transport/link/tls/listen_certificate"] = str(Path(self.cert).resolve())
            out["transport/link/tls/listen_private_key"] = str(Path(self.key).resolve())
        if self.user is not None:
            out["transport/auth/usrpwd/user"] = self.user
            out["transport/auth/usrpwd/password"] = self.password()
        if self.users_file is not None:
            out["transport/auth/usrpwd/dictionary_file"] = str(Path(self.users_file).resolve())
        return out

    def worker_arguments(self) -> list[str]:
        """``stamp worker`` options that give a local worker this side's way in."""
        out = []
        if self.ca is not None:
            out += ["--tls-ca", str(Path(self.ca).resolve())]
        if self.user is not None and self.password_file is not None:
            out += ["--user", self.user, "--password-file", str(Path(self.password_file).resolve())]
        return out

    def check_local_workers(self) -> None:
        """:class:`LinkSecurityError` when local workers could not get in: this side requires
        credentials (``users_file``) but has none of its own to give them."""
        if self.users_file is not None and self.user is None:
            raise LinkSecurityError("local workers need --user and --password-file (one of the "
                                    "--users-file entries) when --users-file is given")


NO_SECURITY = LinkSecurity()


def _read(option: str, path: str) -> str:
    try:
        return Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise LinkSecurityError(f"{option} {path}: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise LinkSecurityError(f"{option} {path}: not a text file") from None


def _check_users(path: str) -> None:
    """The format zenoh reads: ``user:password`` lines, blank lines skipped, no comments."""
    for number, line in enumerate(_read("--users-file", path).splitlines(), start=1):
        if line.strip():
            user, sep, password = line.strip().partition(":")
            if not sep or not user.strip() or not password.strip():
                raise LinkSecurityError(f"--users-file {path}:{number}: expected user:password")
