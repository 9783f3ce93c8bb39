"""The endpoint address and the security of both ends of the link.

Secure by default: the service offers only the Basic256Sha256 policy in SignAndEncrypt mode,
takes only certificate identities (no anonymous access, no user names) and accepts a client
only if its application certificate is in the trusted folder (``CertPaths.trusted``) and its
identity certificate is one of them; the plant pins the service's certificate. The insecure
mode (no signing, no encryption, anyone may call) exists only behind ``--insecure``.

The transport's message size and chunk count are bounded (:data:`LIMITS`) so that no message
on the wire can make either end buffer more than that.
"""

from __future__ import annotations

from dataclasses import dataclass
from urllib.parse import urlparse

from asyncua import Client, Server, ua
from asyncua.common.connection import TransportLimits
from asyncua.crypto import security_policies
from asyncua.crypto.truststore import TrustStore
from asyncua.crypto.validator import CertificateValidator, CertificateValidatorOptions
from asyncua.server.user_managers import CertificateUserManager

from ..errors import ConfigError
from .certs import CLIENT_URI, SERVER_URI, CertPaths, trusted_files

POLICY = "Basic256Sha256 SignAndEncrypt"
"""The one security policy and mode of the secure service, as written in summaries."""

MAX_MESSAGE_BYTES = 1 << 20
"""The largest message either end accepts (1 MiB; a control step's is about 1 kB)."""

LIMITS = TransportLimits(max_recv_buffer=65535, max_send_buffer=65535,
                         max_chunk_count=-(-MAX_MESSAGE_BYTES // 65535),
                         max_message_size=MAX_MESSAGE_BYTES)
"""The transport limits of both ends."""

INSECURE_WARNING = ("--insecure: no signing, no encryption and no client authentication; "
                    "anyone who reaches the endpoint can read and send measurements. For a "
                    "closed test bench only")


@dataclass(frozen=True)
class Endpoint:
    """An ``opc.tcp://HOST:PORT[/PATH]`` address, checked.

    Parameters
    ----------
    url
        The address as given.
    host, port
        Its host and port.
    """

    url: str
    host: str
    port: int

    @classmethod
    def parse(cls, url: str, flag: str) -> Endpoint:
        """``url`` if it is an OPC UA TCP address; else :class:`ConfigError` naming ``flag``."""
        try:
            parts = urlparse(url)
            port = parts.port
        except ValueError as err:
            raise ConfigError(f"{flag} {url!r}: not an address: {err}") from None
        if parts.scheme != "opc.tcp" or not parts.hostname:
            raise ConfigError(f"{flag} {url!r}: expected opc.tcp://HOST:PORT")
        if port is None or not 0 < port < 65536:
            raise ConfigError(f"{flag} {url!r}: expected a port 1–65535, as in "
                              f"opc.tcp://{parts.hostname}:4840")
        return cls(url, parts.hostname, port)


async def secure_server(server: Server, certs: CertPaths | None) -> int:
    """Set up ``server``'s security from ``certs`` (None: insecure); the trusted count."""
    server.limits = LIMITS
    await server.set_application_uri(SERVER_URI)
    if certs is None:
        server.set_security_policy([ua.SecurityPolicyType.NoSecurity])
        server.set_identity_tokens([ua.AnonymousIdentityToken])
        return 0
    await server.load_certificate(str(certs.server_cert))
    await server.load_private_key(str(certs.server_key))
    server.set_security_policy([ua.SecurityPolicyType.Basic256Sha256_SignAndEncrypt])
    server.set_identity_tokens([ua.X509IdentityToken])
    users = CertificateUserManager()
    # asyncua types it a UserManager in all but name
    server.iserver.user_manager = users  # type: ignore[assignment]
    trusted = trusted_files(certs.trusted)  # the trust store's files: DER, or PEM by name
    for path in trusted:
        await users.add_user(path, name=path.stem)
    store = TrustStore([certs.trusted], [])
    await store.load()
    server.set_certificate_validator(CertificateValidator(
        CertificateValidatorOptions.TRUSTED_VALIDATION | CertificateValidatorOptions.PEER_CLIENT,
        store))
    return len(trusted)


async def secure_client(client: Client, certs: CertPaths | None) -> None:
    """Set up ``client``'s security from ``certs`` (None: insecure)."""
    client.application_uri = CLIENT_URI
    if certs is None:
        return
    await client.set_security(security_policies.SecurityPolicyBasic256Sha256,
                              certificate=str(certs.client_cert),
                              private_key=str(certs.client_key),
                              server_certificate=str(certs.server_cert),
                              mode=ua.MessageSecurityMode.SignAndEncrypt)
    # the session's identity: the same certificate
    await client.load_client_certificate(str(certs.client_cert))
    await client.load_private_key(certs.client_key)
