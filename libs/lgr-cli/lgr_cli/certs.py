"""`lgr certs`: a local certificate authority, certificates, passwords and secrets for a secure
deployment (docker-compose.yml, or robots joining a router over a network).

    lgr certs --out secrets [--host router.example.org] [--chown 10001]

writes into `--out` (mode 0700; keys, passwords and env files 0600):

    ca.pem, ca.key             the deployment's CA (keep ca.key off the robots)
    router.pem, router.key     the router's certificate, valid for every `--host` name
    {principal}.pem / .key     one client certificate per principal of `lgr_common.keys.GRANTS`
                               (simulator, perception, mapper, ranker, navigator, evaluator,
                               monitor), common name = principal
    users.txt                  `user:password` lines the router admits (LGR_ZENOH_USERS_FILE)
    router.env                 the router's LGR_ZENOH_* settings
    {principal}.env            LGR_ZENOH_USER/PASSWORD and the TLS file paths of that principal;
                               ranker.env and mapper.env also carry LGR_RANKER_AUTH_TOKEN

Passwords and the ranker token are fresh random secrets (`secrets.token_urlsafe`), never
defaults. The env files name the files where `--out` is on this machine; docker-compose.yml sets
the paths as mounted in its containers itself. Certificates and keys are made with the
`cryptography` package (ECDSA P-256, SHA-256).
"""

from __future__ import annotations

import argparse
import datetime as dt
import ipaddress
import os
import secrets
import sys
from pathlib import Path

from lgr_common.keys import GRANTS

DEFAULT_HOSTS = ("zenoh", "localhost", "127.0.0.1")
"""`zenoh` is the router's name in docker-compose.yml."""


def _names(hosts: list[str]):
    from cryptography import x509

    names = []
    for host in dict.fromkeys(hosts):
        try:
            names.append(x509.IPAddress(ipaddress.ip_address(host)))
        except ValueError:
            names.append(x509.DNSName(host))
    return names


def _key():
    from cryptography.hazmat.primitives.asymmetric import ec

    return ec.generate_private_key(ec.SECP256R1())


def _certificate(common_name: str, key, issuer_name, issuer_key, days: int, *, ca: bool = False,
                 hosts: list[str] = ()):
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    subject = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, common_name)])
    now = dt.datetime.now(dt.timezone.utc)
    builder = (x509.CertificateBuilder().subject_name(subject).issuer_name(issuer_name or subject)
               .public_key(key.public_key()).serial_number(x509.random_serial_number())
               .not_valid_before(now - dt.timedelta(minutes=5)).not_valid_after(now + dt.timedelta(days=days))
               .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False))
    if ca:
        builder = (builder.add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
                   .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True,
                                                content_commitment=False, key_encipherment=False,
                                                data_encipherment=False, key_agreement=False,
                                                encipher_only=False, decipher_only=False), critical=True))
    else:
        # Server and client use: a router serves it, a client presents it (mutual TLS), and a
        # peer-mode process may do both.
        builder = (builder.add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
                   .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=False, crl_sign=False,
                                                content_commitment=False, key_encipherment=False,
                                                data_encipherment=False, key_agreement=True,
                                                encipher_only=False, decipher_only=False), critical=True)
                   .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH,
                                                         ExtendedKeyUsageOID.CLIENT_AUTH]), critical=False)
                   .add_extension(x509.SubjectAlternativeName(_names(list(hosts))), critical=False))
    return builder.sign(issuer_key or key, hashes.SHA256())


def _pem(obj) -> bytes:
    from cryptography.hazmat.primitives import serialization

    if hasattr(obj, "public_bytes") and hasattr(obj, "subject"):
        return obj.public_bytes(serialization.Encoding.PEM)
    return obj.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())


def _write(path: Path, data: bytes | str, secret: bool) -> None:
    data = data.encode() if isinstance(data, str) else data
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600 if secret else 0o644)
    with os.fdopen(fd, "wb") as handle:
        handle.write(data)


def _env(values: dict[str, str]) -> str:
    return "".join(f"{key}={value}\n" for key, value in values.items())


def generate(out: Path, hosts: list[str], days: int = 365) -> dict[str, Path]:
    """Write the CA, the router's and every principal's certificate, the users file and the env
    files into `out`; returns the env file of each process (`router` and every principal)."""
    out.mkdir(parents=True, exist_ok=True)
    os.chmod(out, 0o700)
    ca_key = _key()
    ca = _certificate("LGR deployment CA", ca_key, None, None, days, ca=True)
    _write(out / "ca.pem", _pem(ca), secret=False)
    _write(out / "ca.key", _pem(ca_key), secret=True)

    def issue(name: str, names: list[str]) -> tuple[Path, Path]:
        key = _key()
        certificate = _certificate(name, key, ca.subject, ca_key, days, hosts=names)
        _write(out / f"{name}.pem", _pem(certificate), secret=False)
        _write(out / f"{name}.key", _pem(key), secret=True)
        return (out / f"{name}.pem").resolve(), (out / f"{name}.key").resolve()

    ca_path = (out / "ca.pem").resolve()
    router_cert, router_key = issue("router", list(hosts))
    passwords = {principal: secrets.token_urlsafe(24) for principal in GRANTS}
    _write(out / "users.txt", "".join(f"{user}:{password}\n" for user, password in passwords.items()),
           secret=True)
    envs = {"router": out / "router.env"}
    _write(envs["router"], _env({
        "LGR_ZENOH_TLS_CA": str(ca_path), "LGR_ZENOH_TLS_CERT": str(router_cert), "LGR_ZENOH_TLS_KEY": str(router_key),
        "LGR_ZENOH_USERS_FILE": str((out / "users.txt").resolve()), "LGR_ZENOH_ACCESS_CONTROL": "true",
    }), secret=True)
    ranker_token = secrets.token_urlsafe(32)
    for principal, password in passwords.items():
        cert, key = issue(principal, [principal, "localhost", "127.0.0.1"])
        values = {"LGR_ZENOH_USER": principal, "LGR_ZENOH_PASSWORD": password, "LGR_ZENOH_TLS_CA": str(ca_path),
                  "LGR_ZENOH_TLS_CERT": str(cert), "LGR_ZENOH_TLS_KEY": str(key)}
        if principal in ("ranker", "mapper"):  # the ranker requires it, the mapper sends it
            values["LGR_RANKER_AUTH_TOKEN"] = ranker_token
        envs[principal] = out / f"{principal}.env"
        _write(envs[principal], _env(values), secret=True)
    return envs


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="lgr certs", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("secrets"), help="directory to write (default: ./secrets)")
    parser.add_argument("--host", action="append", default=[],
                        help="a name or address clients use to reach the router (repeatable; "
                             f"always valid for {', '.join(DEFAULT_HOSTS)})")
    parser.add_argument("--days", type=int, default=365, help="validity of the certificates (default 365)")
    parser.add_argument("--force", action="store_true", help="replace an existing CA and every secret")
    parser.add_argument("--chown", type=int, metavar="UID",
                        help="give the files to this user (the containers run as 10001; needs root)")
    args = parser.parse_args(argv)
    if (args.out / "ca.pem").exists() and not args.force:
        print(f"lgr certs: {args.out / 'ca.pem'} exists; --force replaces the CA and every secret "
              "(every process then needs its new files)", file=sys.stderr)
        return 2
    try:
        import cryptography  # noqa: F401
    except ImportError:
        print("lgr certs: needs the `cryptography` package (pip install cryptography)", file=sys.stderr)
        return 2
    envs = generate(args.out, [*DEFAULT_HOSTS, *args.host], args.days)
    if args.chown is not None:
        for path in [args.out, *args.out.iterdir()]:
            os.chown(path, args.chown, -1)
    print(f"lgr certs: wrote a CA, {len(envs)} certificates and env files into {args.out}/ "
          f"(router valid for {', '.join(dict.fromkeys([*DEFAULT_HOSTS, *args.host]))})")
    return 0
