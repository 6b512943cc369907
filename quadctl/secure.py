"""`quadctl secure init DIR`: everything a secured setup needs, in one directory.

- `mavlink.key`: a random passphrase (one word, as MAVProxy's `signing key` takes it); the
  MAVLink 2 signing key of the plant and GCS links is its SHA-256 (`bridge.signing`).
- A certificate authority (`ca.pem`, `ca.key`) and a key and certificate for each zenoh
  role — router, controller, sender, watcher — whose common name is the role (the ACL
  names roles by it), valid for localhost, 127.0.0.1 and the `--host` names given.
- `users.txt`, the router's user/password dictionary, a random password per role.
- The zenoh configurations `router.json5`, `controller.json5`, `sender.json5` and
  `watcher.json5`, from the templates shipped in `quadctl/data/zenoh/` (TLS with mutual
  authentication, user/password, and the router's ACL).

Every file is written 0600 in a 0700 directory; nothing existing is overwritten unless
`force`. Keys and certificates come from the `cryptography` library (ECDSA P-256, SHA-256).
"""

from __future__ import annotations

import datetime
import ipaddress
import os
import secrets
from importlib import resources
from pathlib import Path

ROLES = ("router", "controller", "sender", "watcher")
CLIENT_ROLES = ROLES[1:]
KEY_FILE = "mavlink.key"
DEFAULT_LISTEN = "tls/127.0.0.1:7447"
DEFAULT_CONNECT = "tls/localhost:7447"
VALID_DAYS = 825


class SecureInitError(Exception):
    """A directory that cannot be set up; the message is one line."""


def _private(path: Path, data: bytes) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as fh:
        fh.write(data)
    os.chmod(path, 0o600)  # also when it existed with another mode


def _certificates(hosts: list[str]) -> dict[str, bytes]:
    """CA and role key/certificate PEMs, by file name."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    now = datetime.datetime.now(datetime.UTC)
    validity = (now - datetime.timedelta(minutes=5), now + datetime.timedelta(days=VALID_DAYS))

    def pem_key(key) -> bytes:
        return key.private_bytes(
            serialization.Encoding.PEM,
            serialization.PrivateFormat.PKCS8,
            serialization.NoEncryption(),
        )

    def name(common: str) -> x509.Name:
        return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, common)])

    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca_name = name("quadctl CA")
    ca = (
        x509.CertificateBuilder()
        .subject_name(ca_name)
        .issuer_name(ca_name)
        .public_key(ca_key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(validity[0])
        .not_valid_after(validity[1])
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(
            x509.KeyUsage(True, False, False, False, False, True, True, False, False),
            critical=True,
        )
        .sign(ca_key, hashes.SHA256())
    )
    files = {"ca.key": pem_key(ca_key), "ca.pem": ca.public_bytes(serialization.Encoding.PEM)}
    alt: list[x509.GeneralName] = [x509.DNSName("localhost")]
    for host in ["127.0.0.1", *hosts]:
        try:
            alt.append(x509.IPAddress(ipaddress.ip_address(host)))
        except ValueError:
            alt.append(x509.DNSName(host))
    for role in ROLES:
        key = ec.generate_private_key(ec.SECP256R1())
        cert = (
            x509.CertificateBuilder()
            .subject_name(name(role))
            .issuer_name(ca_name)
            .public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(validity[0])
            .not_valid_after(validity[1])
            .add_extension(x509.SubjectAlternativeName(alt), critical=False)
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(
                x509.ExtendedKeyUsage(
                    [ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]
                ),
                critical=False,
            )
            .sign(ca_key, hashes.SHA256())
        )
        files[f"{role}.key"] = pem_key(key)
        files[f"{role}.pem"] = cert.public_bytes(serialization.Encoding.PEM)
    return files


def template(role: str) -> str:
    """The shipped zenoh configuration template of a role."""
    return resources.files("quadctl").joinpath("data", "zenoh", f"{role}.json5").read_text()


def init(
    directory: str | Path,
    hosts: list[str] | None = None,
    listen: str = DEFAULT_LISTEN,
    connect: list[str] | tuple[str, ...] = (DEFAULT_CONNECT,),
    force: bool = False,
) -> dict[str, Path]:
    """Write the secured setup into `directory`; the files written, by name."""
    root = Path(directory)
    names = [KEY_FILE, "users.txt", "ca.key", "ca.pem"]
    names += [f"{r}.{ext}" for r in ROLES for ext in ("key", "pem", "json5")]
    if root.exists() and not force:
        taken = [n for n in names if (root / n).exists()]
        if taken:
            raise SecureInitError(
                f"{root}: already holds {', '.join(taken[:3])}{' ...' if len(taken) > 3 else ''}"
                " (--force replaces everything, and every key with it)"
            )
    try:
        root.mkdir(parents=True, exist_ok=True)
        os.chmod(root, 0o700)
    except OSError as exc:
        raise SecureInitError(f"{root}: cannot create the directory: {exc.strerror}") from None
    passwords = {role: secrets.token_urlsafe(18) for role in CLIENT_ROLES}
    files = _certificates(list(hosts or ()))
    files[KEY_FILE] = (secrets.token_urlsafe(24) + "\n").encode()
    files["users.txt"] = "".join(f"{r}:{p}\n" for r, p in passwords.items()).encode()
    files["router.json5"] = template("router").replace("@LISTEN@", listen).encode()
    for role in CLIENT_ROLES:
        endpoints = '", "'.join(connect)
        text = template(role).replace("@CONNECT@", endpoints).replace("@PASSWORD@", passwords[role])
        files[f"{role}.json5"] = text.encode()
    written = {}
    for file_name, data in files.items():
        _private(root / file_name, data)
        written[file_name] = root / file_name
    return written


def usage(directory: str | Path) -> str:
    """How to use what `init` wrote."""
    d = Path(directory)
    return f"""\
Secured setup written to {d} (every file 0600). To fly with it:

  quadctl up --realtime --secure {d}
      # router, plant and controller: MAVLink 2 signing on both links, zenoh over TLS

or by hand, one shell each:

  quadctl router --zenoh-config {d}/router.json5
  quadctl plant --realtime --signing-key {d}/{KEY_FILE}
  quadctl controller --realtime --signing-key {d}/{KEY_FILE} --zenoh-config {d}/controller.json5
  quadctl send setpoint 0 0 2 --zenoh-config {d}/sender.json5
  quadctl watch --zenoh-config {d}/watcher.json5

Ground stations sign with the passphrase in {d}/{KEY_FILE} (its SHA-256 is the key):
  MAVProxy:        set allow_unsigned 0; module load signing; signing key PASSPHRASE
  QGroundControl:  the MAVLink 2 signing key in its MAVLink settings: PASSPHRASE
Keep ca.key offline once the certificates are issued; copy each role only what it needs
(its .key, .pem and .json5, and ca.pem)."""
