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
"""

from __future__ import annotations

import datetime
import ipaddress
import os
import socket
from dataclasses import dataclass
from pathlib import Path

from ..errors import ConfigError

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

    def checked(self, side: str, flag: str = "--certs") -> CertPaths:
        """These paths if the files ``side`` (``server`` or ``client``) needs exist.

        Raises
        ------
        ConfigError
            Naming ``flag`` and the first missing file.
        """
        if not self.root.is_dir():
            raise ConfigError(f"{flag} {self.root}: no such folder (make one with "
                              f"'shipgrid serve --init-certs {self.root}')")
        need = ((self.server_cert, self.server_key, self.trusted) if side == "server"
                else (self.client_cert, self.client_key, self.server_cert))
        for path in need:
            if not path.exists():
                raise ConfigError(f"{flag} {self.root}: {path.name} is missing")
        if side == "server" and not any(self.trusted.glob("*.der")):
            raise ConfigError(f"{flag} {self.root}: trusted/ holds no client certificate "
                              f"(*.der)")
        return self


def init_certs(root: str | Path) -> CertPaths:
    """Write a self-signed server and client pair into ``root`` (see the module)."""
    paths = CertPaths(Path(root))
    try:
        paths.trusted.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ConfigError(f"--init-certs {root}: cannot create the folder: "
                          f"{err.strerror or err}") from None
    server = _pair("shipgrid service", SERVER_URI, server=True)
    client = _pair("shipgrid plant", CLIENT_URI, server=False)
    for (cert, key), cert_path, key_path in ((server, paths.server_cert, paths.server_key),
                                             (client, paths.client_cert, paths.client_key)):
        cert_path.write_bytes(cert)
        fd = os.open(key_path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(fd, "wb") as fh:
            fh.write(key)
    (paths.trusted / "client.der").write_bytes(client[0])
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
