"""Zenoh's own security, configured from `LGR_ZENOH_*` settings: TLS with certificates from
files, user/password authentication, and access control rules derived from `keys.GRANTS`
(no cryptography of our own; `lgr certs` makes the certificates and passwords).

    LGR_ZENOH_TLS_CA / _CERT / _KEY   transport/link/tls/{root_ca_certificate, listen_* or
                                      connect_*, enable_mtls}: a listener on `tls/` serves its
                                      certificate and requires one from every client (mutual
                                      TLS); a client presents its own
    LGR_ZENOH_USER / _PASSWORD        transport/auth/usrpwd/{user,password}
    LGR_ZENOH_USERS_FILE              transport/auth/usrpwd/dictionary_file (`user:password`)
    LGR_ZENOH_ACCESS_CONTROL          access_control: default deny, each user the keys
                                      `keys.GRANTS` gives its principal

Zenoh says only "Unable to connect" when a router refuses a client, whatever the reason;
`explain_refusal` probes the router with the same files (a TLS handshake of Python's own) to
name the setting that is wrong.
"""

from __future__ import annotations

import ipaddress
import json
import socket
import ssl
from pathlib import Path

import zenoh

from lgr_common import keys
from lgr_common.errors import SettingError
from lgr_common.settings import LgrSettings

INSECURE = ("insecure loopback mode: no TLS, no authentication, no access control "
            "(for one machine; `lgr certs` sets up the secure mode for a network)")

# (message, flow) pairs a role needs, as the router sees them: an ingress rule filters what the
# principal sends, an egress rule what the router forwards to it.
_ROLE_MESSAGES: dict[str, tuple[tuple[str, str], ...]] = {
    "publish": (("put", "ingress"),),
    "subscribe": (("declare_subscriber", "ingress"), ("put", "egress")),
    "query": (("query", "ingress"), ("reply", "egress")),
    "answer": (("declare_queryable", "ingress"), ("query", "egress"), ("reply", "ingress")),
}


# Every admitted session may learn where subscribers and queryables are (routing metadata, no
# data): a Zenoh client sends a publication only once it knows a subscriber matches, and the
# router forwards a wildcard subscription (`lgr/*/health/*`) as it is, which no narrower rule
# of the publisher's would include.
_ROUTING = {"id": "routing", "permission": "allow", "messages": ["declare_subscriber", "declare_queryable"],
            "flows": ["egress"], "key_exprs": [f"{keys.ROOT}/**"]}


def access_control(grants: dict[str, keys.Grant] = keys.GRANTS) -> dict:
    """Zenoh's `access_control` section: deny by default; each principal (matched by its
    user name) is allowed exactly the messages of its roles on its keys."""
    rules, subjects, policies = [_ROUTING], [], []
    for principal, grant in grants.items():
        subjects.append({"id": principal, "usernames": [principal]})
        ids = [_ROUTING["id"]]
        for role, pairs in _ROLE_MESSAGES.items():
            key_exprs = list(getattr(grant, role))
            if not key_exprs:
                continue
            for message, flow in pairs:
                rule_id = f"{principal}:{role}:{message}:{flow}"
                rules.append({"id": rule_id, "permission": "allow", "messages": [message], "flows": [flow],
                              "key_exprs": key_exprs})
                ids.append(rule_id)
        if ids:
            policies.append({"id": principal, "rules": ids, "subjects": [principal]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


def _tls(endpoints: list[str]) -> bool:
    return any(endpoint.startswith("tls/") for endpoint in endpoints)


def is_secure(settings: LgrSettings) -> bool:
    return bool(settings.zenoh_tls_ca or settings.zenoh_user or settings.zenoh_users_file
                or settings.zenoh_access_control)


def exposed(settings: LgrSettings, listen: list[str]) -> list[str]:
    """Endpoints an insecure process listens on beyond loopback (worth a warning)."""
    if is_secure(settings):
        return []
    out = []
    for endpoint in listen:
        try:
            _, host, _ = _host_port(endpoint)
            loopback = host == "localhost" or ipaddress.ip_address(host).is_loopback
        except ValueError:
            loopback = False
        if not loopback:
            out.append(endpoint)
    return out


def posture(settings: LgrSettings, listen: list[str], connect: list[str]) -> str:
    """One line for the log: how this process's Zenoh session is protected."""
    if not is_secure(settings) and not _tls(listen + connect):
        return INSECURE
    parts = []
    if _tls(listen + connect):
        parts.append("TLS" + (" with client certificate" if settings.zenoh_tls_cert else ""))
    if settings.zenoh_user:
        parts.append(f"user {settings.zenoh_user}")
    if settings.zenoh_users_file:
        parts.append(f"admits the users of {settings.zenoh_users_file}")
    if settings.zenoh_access_control:
        parts.append("access control from lgr_common.keys.GRANTS")
    return "secure mode: " + ", ".join(parts)


def validate(settings: LgrSettings, listen: list[str], connect: list[str]) -> None:
    """Settings that cannot work together, and files that cannot be read, as SettingError."""
    if _tls(listen + connect) and settings.zenoh_tls_ca is None:
        raise SettingError("LGR_ZENOH_TLS_CA", "a tls/ endpoint needs the CA certificate (PEM) of the deployment")
    if _tls(listen) and settings.zenoh_tls_cert is None:
        raise SettingError("LGR_ZENOH_TLS_CERT", "listening on tls/ needs this process's certificate")
    if (settings.zenoh_tls_cert is None) != (settings.zenoh_tls_key is None):
        missing = "LGR_ZENOH_TLS_KEY" if settings.zenoh_tls_key is None else "LGR_ZENOH_TLS_CERT"
        raise SettingError(missing, "a certificate and its private key go together; set both")
    if settings.zenoh_password is not None and not settings.zenoh_user:
        raise SettingError("LGR_ZENOH_USER", "a password needs a user name")
    if settings.zenoh_user and settings.zenoh_password is None:
        raise SettingError("LGR_ZENOH_PASSWORD", f"user {settings.zenoh_user!r} needs its password")
    if settings.zenoh_access_control and settings.zenoh_users_file is None:
        raise SettingError("LGR_ZENOH_USERS_FILE", "access control matches users: it needs the users file")
    for variable, path in (("LGR_ZENOH_TLS_CA", settings.zenoh_tls_ca), ("LGR_ZENOH_TLS_CERT", settings.zenoh_tls_cert),
                           ("LGR_ZENOH_TLS_KEY", settings.zenoh_tls_key),
                           ("LGR_ZENOH_USERS_FILE", settings.zenoh_users_file)):
        if path is not None:
            try:
                Path(path).read_bytes()
            except OSError as exc:
                raise SettingError(variable, f"cannot read {path}: {exc.strerror or exc}") from None
    if settings.zenoh_tls_ca is not None:
        check_certificate(settings, as_server=_tls(listen))


def _context(settings: LgrSettings, verify: bool, present: bool) -> ssl.SSLContext:
    context = ssl.SSLContext(ssl.PROTOCOL_TLS_CLIENT)
    context.check_hostname = False
    context.verify_mode = ssl.CERT_REQUIRED if verify else ssl.CERT_NONE
    if verify:
        try:
            context.load_verify_locations(cafile=str(settings.zenoh_tls_ca))
        except ssl.SSLError as exc:
            raise SettingError("LGR_ZENOH_TLS_CA", f"{settings.zenoh_tls_ca} is not a PEM certificate ({exc.reason})") from None
    if present:
        _load_chain(context, settings)
    return context


def _load_chain(context: ssl.SSLContext, settings: LgrSettings) -> None:
    try:
        ssl.PEM_cert_to_DER_cert(Path(settings.zenoh_tls_cert).read_text())
    except (ValueError, UnicodeDecodeError):
        raise SettingError("LGR_ZENOH_TLS_CERT", f"{settings.zenoh_tls_cert} is not a PEM certificate") from None
    try:
        context.load_cert_chain(str(settings.zenoh_tls_cert), str(settings.zenoh_tls_key))
    except ssl.SSLError as exc:
        raise SettingError("LGR_ZENOH_TLS_KEY", f"{settings.zenoh_tls_key} is not the private key of "
                                                f"{settings.zenoh_tls_cert} ({exc.reason})") from None


def check_certificate(settings: LgrSettings, as_server: bool) -> None:
    """The certificate parses, matches its key, is signed by the CA and valid now: checked by a
    TLS handshake in memory between two contexts built from the same files (the CA checks it as
    a server certificate for a listener, as a client certificate otherwise)."""
    _context(settings, verify=True, present=False)  # the CA parses
    if settings.zenoh_tls_cert is None:
        return
    server = ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER)
    _load_chain(server, settings)
    if as_server:
        client = _context(settings, verify=True, present=False)
    else:
        server.verify_mode = ssl.CERT_REQUIRED
        server.load_verify_locations(cafile=str(settings.zenoh_tls_ca))
        client = _context(settings, verify=False, present=True)
    error = _handshake_in_memory(client, server)
    if error is not None:
        raise SettingError("LGR_ZENOH_TLS_CERT", f"{settings.zenoh_tls_cert} is not accepted by LGR_ZENOH_TLS_CA "
                                                 f"{settings.zenoh_tls_ca}: {error}")


def _handshake_in_memory(client_context: ssl.SSLContext, server_context: ssl.SSLContext) -> str | None:
    c_in, c_out, s_in, s_out = ssl.MemoryBIO(), ssl.MemoryBIO(), ssl.MemoryBIO(), ssl.MemoryBIO()
    client = client_context.wrap_bio(c_in, c_out, server_side=False)
    server = server_context.wrap_bio(s_in, s_out, server_side=True)
    done = {"client": False, "server": False}
    for _ in range(20):
        for name, end in (("client", client), ("server", server)):
            if done[name]:
                continue
            try:
                end.do_handshake()
                done[name] = True
            except ssl.SSLWantReadError:
                pass
            except ssl.SSLCertVerificationError as exc:
                return exc.verify_message or str(exc)
            except ssl.SSLError as exc:
                return exc.reason or str(exc)
        s_in.write(c_out.read())
        c_in.write(s_out.read())
        if all(done.values()):
            # TLS 1.3: the server's verdict on the client certificate arrives after the
            # client's handshake; a read brings it.
            try:
                client.read(1)
            except ssl.SSLWantReadError:
                return None
            except ssl.SSLError as exc:
                return exc.reason or str(exc)
            return None
    return "the handshake did not finish"


def apply(config: zenoh.Config, settings: LgrSettings, listen: list[str], connect: list[str]) -> None:
    """Insert the TLS, authentication and access control sections the settings ask for."""
    validate(settings, listen, connect)

    def insert(path: str, value: object) -> None:
        config.insert_json5(path, json.dumps(value))

    if settings.zenoh_tls_ca is not None:
        insert("transport/link/tls/root_ca_certificate", str(settings.zenoh_tls_ca))
    if settings.zenoh_tls_cert is not None:
        if _tls(listen):
            insert("transport/link/tls/listen_certificate", str(settings.zenoh_tls_cert))
            insert("transport/link/tls/listen_private_key", str(settings.zenoh_tls_key))
        insert("transport/link/tls/connect_certificate", str(settings.zenoh_tls_cert))
        insert("transport/link/tls/connect_private_key", str(settings.zenoh_tls_key))
        # A listener requires a client certificate signed by the CA; a client sends its own.
        insert("transport/link/tls/enable_mtls", True)
    if settings.zenoh_user:
        insert("transport/auth/usrpwd/user", settings.zenoh_user)
        insert("transport/auth/usrpwd/password", settings.zenoh_password.get_secret_value())
    if settings.zenoh_users_file is not None:
        insert("transport/auth/usrpwd/dictionary_file", str(settings.zenoh_users_file))
    if settings.zenoh_access_control:
        insert("access_control", access_control())


# -- why a router refused us -------------------------------------------------------------------
def _host_port(endpoint: str) -> tuple[str, str, int]:
    protocol, _, address = endpoint.partition("/")
    address = address.split("#", 1)[0].split("?", 1)[0]
    host, _, port = address.rpartition(":")
    return protocol, host.strip("[]"), int(port)


def explain_refusal(settings: LgrSettings, connect: list[str], error: Exception) -> SettingError:
    """The setting to fix when Zenoh could not open a client session on `connect`."""
    reasons: list[SettingError] = []
    for endpoint in connect:
        try:
            protocol, host, port = _host_port(endpoint)
        except ValueError:
            return SettingError("LGR_ZENOH_CONNECT", f"{endpoint!r} is not a Zenoh endpoint (tls/HOST:PORT)")
        reasons.append(_probe(settings, endpoint, protocol, host, port))
    # A refusal by a router that is there says more than an endpoint where nothing answers.
    reasons.sort(key=lambda reason: reason.variable == "LGR_ZENOH_CONNECT")
    if reasons:
        return reasons[0]
    return SettingError("LGR_ZENOH_CONNECT", f"no endpoint to connect to ({error})")


def _probe(settings: LgrSettings, endpoint: str, protocol: str, host: str, port: int) -> SettingError:
    try:
        raw = socket.create_connection((host, port), timeout=3.0)
    except OSError as exc:
        return SettingError("LGR_ZENOH_CONNECT", f"nothing answers at {endpoint} ({exc.strerror or exc})")
    with raw:
        if protocol == "tls":
            problem = _probe_tls(settings, raw, endpoint, host)
            if problem is not None:
                return problem
    if not settings.zenoh_user:
        return SettingError("LGR_ZENOH_USER", f"the router at {endpoint} refused this process: it has no "
                                              "user and password (LGR_ZENOH_USER, LGR_ZENOH_PASSWORD)")
    return SettingError("LGR_ZENOH_PASSWORD", f"the router at {endpoint} refused user {settings.zenoh_user!r}: "
                                              "wrong LGR_ZENOH_USER or LGR_ZENOH_PASSWORD")


def _probe_tls(settings: LgrSettings, raw: socket.socket, endpoint: str, host: str) -> SettingError | None:
    context = _context(settings, verify=True, present=settings.zenoh_tls_cert is not None)
    context.check_hostname = True
    try:
        with context.wrap_socket(raw, server_hostname=host) as tls:
            tls.settimeout(1.0)
            try:
                tls.recv(1)  # TLS 1.3: the server's verdict on our certificate comes after the handshake
            except (TimeoutError, socket.timeout):
                return None
    except ssl.SSLCertVerificationError as exc:
        if "mismatch" in (exc.verify_message or ""):
            return SettingError("LGR_ZENOH_CONNECT", f"the router's certificate is not valid for {host!r} "
                                                     f"({exc.verify_message}): dial a name it was made for, or "
                                                     f"remake it with `lgr certs --host {host}`")
        return SettingError("LGR_ZENOH_TLS_CA", f"the router at {endpoint} presents a certificate that "
                                                f"{settings.zenoh_tls_ca} does not accept: {exc.verify_message}")
    except ssl.SSLError as exc:
        if settings.zenoh_tls_cert is None:
            return SettingError("LGR_ZENOH_TLS_CERT", f"the router at {endpoint} requires a client certificate "
                                                      f"({exc.reason})")
        return SettingError("LGR_ZENOH_TLS_CERT", f"the router at {endpoint} refused {settings.zenoh_tls_cert} "
                                                  f"({exc.reason})")
    except OSError:
        return None
    return None
