"""CURVE certificates: the files ``isostream keygen DIR NAME`` writes.

``NAME.key`` holds the public key (mode 0644), ``NAME.key_secret`` both keys
(mode 0600), in ZeroMQ's certificate format (czmq's zcert, pyzmq's zmq.auth):

    metadata
    curve
        public-key = "<40 Z85 characters>"
        secret-key = "<40 Z85 characters>"      (secret file only)

A key's name is its file name without ``.key``; the daemon's allowlists and
its ZAP answers use that name (a gateway's key name is its gateway id).
"""
import collections
import os
import re
import time

import zmq

MAX_CERTIFICATE_BYTES = 64 * 1024
_Z85 = re.compile(r"^[0-9a-zA-Z.\-:+=^!/*?&<>()\[\]{}@%$#]{40}$")
_NAME = re.compile(r"^[A-Za-z0-9_\-][A-Za-z0-9._\-]{0,63}$")

Certificate = collections.namedtuple("Certificate", "public_key secret_key")
Certificate.__doc__ = "A certificate's keys as Z85 text; secret_key is None in a public certificate."


def _header(secret):
    when = time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime())
    text = f"#   ****  Generated on {when} by isostream keygen  ****\n"
    if secret:
        text += ("#   ZeroMQ CURVE **Secret** Certificate\n"
                 "#   DO NOT PROVIDE THIS FILE TO OTHER USERS nor change its permissions.\n")
    else:
        text += ("#   ZeroMQ CURVE Public Certificate\n"
                 "#   Exchange securely, or use a secure mechanism to verify the contents\n"
                 "#   of this file after exchange.\n")
    return text


def keygen(folder, name):
    """Writes a new key pair as ``folder/name.key`` and ``folder/name.key_secret``
    (the folder is made if missing) and returns their paths ``(public, secret)``.

    Raises ValueError for a name that is not 1-64 letters, digits, '.', '_'
    or '-' (not starting with '.'), FileExistsError when either file exists
    (a key is never replaced), OSError when the folder cannot be written.
    """
    if not isinstance(name, str) or not _NAME.match(name):
        raise ValueError(f"name: {name!r}: use 1-64 letters, digits, '.', '_' or '-', not starting with '.'")
    folder = os.fspath(folder)
    os.makedirs(folder, exist_ok=True)
    public = os.path.join(folder, name + ".key")
    secret = public + "_secret"
    for p in (public, secret):
        if os.path.exists(p):
            raise FileExistsError(f"{p} exists: a key is never replaced (remove it first)")
    pk, sk = (k.decode("ascii") for k in zmq.curve_keypair())
    body = f'\nmetadata\ncurve\n    public-key = "{pk}"\n'
    _write(secret, _header(True) + body + f'    secret-key = "{sk}"\n', 0o600)
    try:
        _write(public, _header(False) + body, 0o644)
    except BaseException:
        os.unlink(secret)
        raise
    return public, secret


def _write(path, text, mode):
    # O_EXCL: a file that appeared since the check is not replaced either.
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, mode)
    with os.fdopen(fd, "w") as f:
        f.write(text)
    os.chmod(path, mode)  # whatever the umask


def read_certificate(path):
    """The keys of a certificate file. Raises OSError when it cannot be read
    and ValueError naming the file when it is not a certificate, its keys are
    not 40 Z85 characters, or its secret key does not belong to its public key."""
    path = os.fspath(path)
    with open(path, "rb") as f:
        raw = f.read(MAX_CERTIFICATE_BYTES + 1)
    if len(raw) > MAX_CERTIFICATE_BYTES:
        raise ValueError(f"{path}: larger than {MAX_CERTIFICATE_BYTES} bytes: not a certificate")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise ValueError(f"{path}: not a text file: not a certificate") from None
    section, keys = None, {}
    for line in text.splitlines():
        content = line.strip()
        if not content or content.startswith("#"):
            continue
        if not line[0].isspace():
            section = content
            continue
        if section != "curve" or "=" not in content:
            continue
        key, value = (s.strip() for s in content.split("=", 1))
        if len(value) >= 2 and value[0] == value[-1] and value[0] in "\"'":
            value = value[1:-1]
        if key in ("public-key", "secret-key"):
            keys[key] = value
    public = keys.get("public-key", "")
    if not _Z85.match(public):
        raise ValueError(f"{path}: no valid public-key (40 Z85 characters) in its curve section")
    secret = keys.get("secret-key")
    if secret is not None:
        if not _Z85.match(secret):
            raise ValueError(f"{path}: the secret-key is not 40 Z85 characters")
        if zmq.curve_public(secret.encode("ascii")).decode("ascii") != public:
            raise ValueError(f"{path}: the secret-key does not belong to the public-key")
    return Certificate(public, secret)
