"""Certificates of a test bench: a self-signed server and client pair, and where they lie.

``shipgrid serve --init-certs DIR`` writes::

    DIR/server.der, DIR/server_key.pem     the service's certificate and private key
    DIR/client.der, DIR/client_key.pem     the plant's
    DIR/trusted/client.der                 the client certificates the service accepts

Each certificate is self-signed (RSA 2048, SHA-256, valid for :data:`VALID_DAYS` days) and
carries its OPC UA application URI in the subject alternative name, beside ``localhost``,
the host name and 127.0.0.1, as OPC UA requires; the key usages are those of an OPC UA
application instance certificate. The private keys are written readable by the owner only.
A real installation puts its own certificates (from the ship's PKI) in the same places, and
the service trusts exactly the certificates in ``DIR/trusted/``.

:func:`init_certs` never overwrites: a folder that already holds any of these files is
refused, since a new pair locks out every client that holds the old certificate.
:meth:`CertPaths.checked` loads every certificate and key a side uses before anything
starts, and refuses a file that does not parse or a private key that is not the one of its
certificate.
"""

from __future__ import annotations

import datetime
import ipaddress
import os
import re
import socket
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from ..errors import ConfigError

if TYPE_CHECKING:
    from cryptography import x509
    from cryptography.hazmat.primitives.asymmetric.rsa import RSAPrivateKey

SERVER_URI = "urn:shipgrid:service"
"""The service's application URI (in its certificate's SAN)."""

CLIENT_URI = "urn:shipgrid:plant"
"""The plant's application URI (in its certificate's SAN)."""

VALID_DAYS = 365
"""How long a certificate made by :func:`init_certs` is valid."""


@dataclass(frozen=True)
class CertPaths:
    """The files of a certificate folder (see the module).

    Parameters
    ----------
    root
        The folder.
    """

    root: Path

    @property
    def server_cert(self) -> Path:
        """The service's certificate (DER)."""
        return self.root / "server.der"

    @property
    def server_key(self) -> Path:
        """The service's private key (PEM)."""
        return self.root / "server_key.pem"

    @property
    def client_cert(self) -> Path:
        """The plant's certificate (DER)."""
        return self.root / "client.der"

    @property
    def client_key(self) -> Path:
        """The plant's private key (PEM)."""
        return self.root / "client_key.pem"

    @property
    def trusted(self) -> Path:
        """The folder of the client certificates the service accepts."""
        return self.root / "trusted"

    @property
    def files(self) -> tuple[Path, ...]:
        """The files :func:`init_certs` writes."""
        return (self.server_cert, self.server_key, self.client_cert, self.client_key,
                self.trusted / "client.der")

    def checked(self, side: str, flag: str = "--certs") -> CertPaths:
        """These paths if the files ``side`` (``server`` or ``client``) needs are sound.

        Every certificate and key the side uses is loaded, as the OPC UA library will load
        it: the service's ``server.der``, ``server_key.pem`` and each certificate in
        ``trusted/``; the plant's ``client.der``, ``client_key.pem`` and the ``server.der``
        it pins. Each private key must be the one of its side's certificate.

        Parameters
        ----------
        side
            ``server`` (``shipgrid serve``) or ``client`` (``shipgrid plant``).
        flag
            The option that named the folder, for the messages.

        Returns
        -------
        CertPaths
            ``self``.

        Raises
        ------
        ConfigError
            Naming ``flag``, the folder and the first missing, unreadable or malformed file,
            or both files of a key that does not match its certificate.
        """
        if not self.root.is_dir():
            raise ConfigError(f"{flag} {self.root}: no such folder (make one with "
                              f"'shipgrid serve --init-certs {self.root}')")
        need = ((self.server_cert, self.server_key, self.trusted) if side == "server"
                else (self.client_cert, self.client_key, self.server_cert))
        for path in need:
            if not path.exists():
                raise ConfigError(f"{flag} {self.root}: {path.name} is missing")
        if side == "server" and not trusted_files(self.trusted):
            raise ConfigError(f"{flag} {self.root}: trusted/ holds no client certificate "
                              f"(*.der, or *.pem)")
        where = f"{flag} {self.root}"
        cert_path, key_path = ((self.server_cert, self.server_key) if side == "server"
                               else (self.client_cert, self.client_key))
        cert = load_certificate(cert_path, where, self.root)
        key = load_private_key(key_path, where, self.root)
        _check_pair(cert, key, cert_path, key_path, where, self.root)
        if side == "server":
            for path in trusted_files(self.trusted):
                load_certificate(path, where, self.root)
        else:
            load_certificate(self.server_cert, where, self.root)
        return self


def trusted_files(folder: Path) -> list[Path]:
    """The files of ``folder`` that the OPC UA trust store loads as certificates.

    Parameters
    ----------
    folder
        A trusted folder (:attr:`CertPaths.trusted`).

    Returns
    -------
    list of Path
        Sorted; the names the library matches (a dot, then ``der`` or ``pem`` in the name).
    """
    return sorted(p for p in folder.glob("*.*")
                  if re.match(".*(der|pem)", p.name.lower()) and p.is_file())


def _name(path: Path, root: Path) -> str:
    """``path`` relative to ``root`` (as the messages name it), else as it is."""
    try:
        return str(path.relative_to(root))
    except ValueError:
        return str(path)


def _read(path: Path, where: str, root: Path) -> bytes:
    """The bytes of ``path``; a :class:`ConfigError` if it cannot be read."""
    try:
        return path.read_bytes()
    except OSError as err:
        raise ConfigError(f"{where}: {_name(path, root)}: cannot read: "
                          f"{err.strerror or err}") from None


def _why(err: Exception) -> str:
    """The short reason in a ``cryptography`` parse error."""
    text = re.sub(r"Unable to load PEM file\. See \S+ for more details\. ", "", str(err))
    return text if len(text) <= 120 else text[:117] + "..."


def load_certificate(path: Path, where: str, root: Path) -> x509.Certificate:
    """The X.509 certificate in ``path``: DER, or PEM if its name ends in ``.pem``.

    Parameters
    ----------
    path
        The file.
    where
        What the messages start with (the option and the folder).
    root
        The certificate folder; the messages name ``path`` relative to it.

    Returns
    -------
    cryptography.x509.Certificate
        The certificate.

    Raises
    ------
    ConfigError
        If the file cannot be read or holds no certificate in that encoding.
    """
    from cryptography import x509

    data = _read(path, where, root)
    pem = path.suffix.lower() == ".pem"
    kind = "PEM" if pem else "DER"
    if not data:
        raise ConfigError(f"{where}: {_name(path, root)} is not a {kind} certificate "
                          f"(the file is empty)")
    if not pem and data.lstrip().startswith(b"-----BEGIN"):
        raise ConfigError(f"{where}: {_name(path, root)} is not a DER certificate (it is "
                          f"PEM text; convert it to DER, as 'openssl x509 -outform der' does)")
    try:
        return (x509.load_pem_x509_certificate(data) if pem
                else x509.load_der_x509_certificate(data))
    except ValueError as err:
        raise ConfigError(f"{where}: {_name(path, root)} is not a {kind} certificate "
                          f"({_why(err)})") from None


def load_private_key(path: Path, where: str, root: Path) -> RSAPrivateKey:
    """The unencrypted RSA private key in the PEM file ``path``.

    Parameters
    ----------
    path, where, root
        As for :func:`load_certificate`.

    Returns
    -------
    cryptography.hazmat.primitives.asymmetric.rsa.RSAPrivateKey
        The key (RSA: Basic256Sha256 takes no other).

    Raises
    ------
    ConfigError
        If the file cannot be read, holds no PEM private key, is encrypted or holds a key
        that is not RSA.
    """
    from cryptography.exceptions import UnsupportedAlgorithm
    from cryptography.hazmat.primitives import serialization
    from cryptography.hazmat.primitives.asymmetric import rsa

    data = _read(path, where, root)
    name = _name(path, root)
    if not data:
        raise ConfigError(f"{where}: {name} is not a PEM private key (the file is empty)")
    try:
        key = serialization.load_pem_private_key(data, password=None)
    except TypeError:  # a password is needed
        raise ConfigError(f"{where}: {name} is an encrypted private key; the service and "
                          f"the plant need it unencrypted (readable by their user only)"
                          ) from None
    except (ValueError, UnsupportedAlgorithm) as err:
        raise ConfigError(f"{where}: {name} is not a PEM private key ({_why(err)})") from None
    if not isinstance(key, rsa.RSAPrivateKey):
        raise ConfigError(f"{where}: {name} is not an RSA private key (Basic256Sha256 "
                          f"needs RSA)")
    return key


def _check_pair(cert: x509.Certificate, key: RSAPrivateKey, cert_path: Path,
                key_path: Path, where: str, root: Path) -> None:
    """A :class:`ConfigError` naming both files unless ``key`` is ``cert``'s private key."""
    from cryptography.hazmat.primitives import serialization

    der, spki = serialization.Encoding.DER, serialization.PublicFormat.SubjectPublicKeyInfo
    if cert.public_key().public_bytes(der, spki) != key.public_key().public_bytes(der, spki):
        raise ConfigError(f"{where}: {_name(key_path, root)} is not the private key of "
                          f"{_name(cert_path, root)} (their public keys differ; put the key "
                          f"made with that certificate beside it)")


def init_certs(root: str | Path) -> CertPaths:
    """Write a self-signed server and client pair into ``root`` (see the module).

    Parameters
    ----------
    root
        The folder; made if missing. It may hold other files, but none of those this writes.

    Returns
    -------
    CertPaths
        The paths of the new files.

    Raises
    ------
    ConfigError
        If the folder cannot be made or written, or already holds any of the files (they are
        never overwritten: the clients that hold the old certificate would be locked out).
    """
    paths = CertPaths(Path(root))
    there = [_name(p, paths.root) for p in paths.files if os.path.lexists(p)]
    if there:
        raise ConfigError(f"--init-certs {root}: {', '.join(there)} already "
                          f"{'exists' if len(there) == 1 else 'exist'}; not overwritten (a "
                          f"new pair locks out the clients that hold the old certificate). "
                          f"Remove {'it' if len(there) == 1 else 'them'} first, or choose "
                          f"another folder")
    try:
        paths.trusted.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ConfigError(f"--init-certs {root}: cannot create the folder: "
                          f"{err.strerror or err}") from None
    server = _pair("shipgrid service", SERVER_URI, server=True)
    client = _pair("shipgrid plant", CLIENT_URI, server=False)
    for path, data, mode in ((paths.server_cert, server[0], 0o644),
                             (paths.server_key, server[1], 0o600),
                             (paths.client_cert, client[0], 0o644),
                             (paths.client_key, client[1], 0o600),
                             (paths.trusted / "client.der", client[0], 0o644)):
        try:
            fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, mode)
            with os.fdopen(fd, "wb") as fh:
                fh.write(data)
        except FileExistsError:  # made meanwhile by someone else: still not overwritten
            raise ConfigError(f"--init-certs {root}: {_name(path, paths.root)} already "
                              f"exists; not overwritten") from None
        except OSError as err:
            raise ConfigError(f"--init-certs {root}: cannot write "
                              f"{_name(path, paths.root)}: {err.strerror or err}") from None
    return paths


def _pair(name: str, uri: str, *, server: bool) -> tuple[bytes, bytes]:
    """A self-signed certificate (DER) and its private key (PEM) for application ``uri``."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import rsa
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    key = rsa.generate_private_key(public_exponent=65537, key_size=2048)
    subject = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name),
                         x509.NameAttribute(NameOID.ORGANIZATION_NAME, "shipgrid")])
    now = datetime.datetime.now(datetime.UTC)
    usage = ExtendedKeyUsageOID.SERVER_AUTH if server else ExtendedKeyUsageOID.CLIENT_AUTH
    cert = (
        x509.CertificateBuilder()
        .subject_name(subject).issuer_name(subject).public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(minutes=5))
        .not_valid_after(now + datetime.timedelta(days=VALID_DAYS))
        .add_extension(x509.SubjectAlternativeName([
            x509.UniformResourceIdentifier(uri), x509.DNSName("localhost"),
            x509.DNSName(socket.gethostname()),
            x509.IPAddress(ipaddress.ip_address("127.0.0.1"))]), critical=False)
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(x509.KeyUsage(digital_signature=True, content_commitment=True,
                                     key_encipherment=True, data_encipherment=True,
                                     key_agreement=False, key_cert_sign=False, crl_sign=False,
                                     encipher_only=False, decipher_only=False), critical=True)
        .add_extension(x509.ExtendedKeyUsage([usage]), critical=False)
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()),
                       critical=False)
        .sign(key, hashes.SHA256())
    )
    pem = key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                            serialization.NoEncryption())
    return cert.public_bytes(serialization.Encoding.DER), pem
