"""Argument types and option groups the ``stamp`` sub-commands share; the types' messages name
the bad value."""

from __future__ import annotations

import argparse

from common.link_security import LinkSecurity


def non_negative_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got '{text}'") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be 0 or more, got {value}")
    return value


def positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got '{text}'") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {value}")
    return value


def fraction(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number in [0, 1], got '{text}'") from None
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"must be in [0, 1], got {value}")
    return value


def add_security_arguments(parser: argparse.ArgumentParser, *, listens: bool,
                           connects: bool) -> None:
    """The TLS and user/password options (:mod:`common.link_security`) of a command that
    listens for sessions, connects to them, or both."""
    group = parser.add_argument_group("link security (zenoh TLS and user/password)")
    if connects:
        group.add_argument("--tls-ca", metavar="PEM",
                           help="certificate of the authority that signed the certificate of "
                                "the tls/ endpoints this process connects to")
    if listens:
        group.add_argument("--tls-cert", metavar="PEM",
                           help="this process's certificate, to listen on tls/ endpoints; it "
                                "must name the addresses others connect to")
        group.add_argument("--tls-key", metavar="PEM", help="the private key of --tls-cert")
        group.add_argument("--users-file", metavar="FILE",
                           help="user:password lines: refuse sessions that connect without one "
                                "of them")
    if connects:
        group.add_argument("--user", metavar="NAME",
                           help="user name to give when connecting (with --password-file)")
        group.add_argument("--password-file", metavar="FILE",
                           help="file whose first line is the password of --user")


def security_from(args: argparse.Namespace) -> LinkSecurity:
    """The :class:`~common.link_security.LinkSecurity` of the options
    :func:`add_security_arguments` added (absent ones are ``None``)."""
    return LinkSecurity(ca=getattr(args, "tls_ca", None), cert=getattr(args, "tls_cert", None),
                        key=getattr(args, "tls_key", None), user=getattr(args, "user", None),
                        password_file=getattr(args, "password_file", None),
                        users_file=getattr(args, "users_file", None))
