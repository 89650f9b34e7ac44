#!/usr/bin/env bash
# Mutual-TLS material for the humanav bus: a CA, the router's certificate and one client
# certificate per service (common name = service name = ACL subject in router-mtls.json5).
#
#   deploy/certs/gen-certs.sh [-o OUT_DIR] [-d DAYS] [-s EXTRA_ROUTER_SAN]... [SERVICE...]
#
# OUT_DIR defaults to deploy/certs/out (git-ignored). Services default to every service of
# services/registry.py plus `ops` (tests/deploy checks the list). The router certificate is
# valid for DNS:zenoh (the compose service), DNS:localhost, IP:127.0.0.1 and every -s value
# (e.g. -s DNS:walker1.local -s IP:192.168.1.20 for a LAN / router-to-router set-up).
# An existing CA is reused (so adding a service does not invalidate the others); delete
# OUT_DIR to start over. Private keys are PKCS#8 EC P-256, mode 0600.
set -euo pipefail

OUT="$(cd "$(dirname "$0")" && pwd)/out"
DAYS=825
SANS=("DNS:zenoh" "DNS:localhost" "IP:127.0.0.1")
DEFAULT_SERVICES=(motor-bridge localiser reconstructor classifier perception controller api recorder ops)

while getopts "o:d:s:h" opt; do
    case "$opt" in
        o) OUT="$OPTARG" ;;
        d) DAYS="$OPTARG" ;;
        s) SANS+=("$OPTARG") ;;
        h) sed -n '2,13p' "$0"; exit 0 ;;
        *) echo "usage: $0 [-o OUT_DIR] [-d DAYS] [-s SAN]... [SERVICE...]" >&2; exit 2 ;;
    esac
done
shift $((OPTIND - 1))
SERVICES=("$@")
[ ${#SERVICES[@]} -gt 0 ] || SERVICES=("${DEFAULT_SERVICES[@]}")

command -v openssl >/dev/null || { echo "gen-certs.sh: openssl not found (apt-get install openssl)" >&2; exit 1; }
mkdir -p "$OUT"
umask 077
cd "$OUT"

key() { openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$1" 2>/dev/null; }

if [ ! -f ca.pem ] || [ ! -f ca.key ]; then
    key ca.key
    openssl req -x509 -new -key ca.key -sha256 -days "$DAYS" -subj "/CN=humanav bus CA" \
        -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign" \
        -out ca.pem
    echo "created CA $OUT/ca.pem"
fi

sign() { # name cn san eku
    local name="$1" cn="$2" san="$3" eku="$4" ext
    key "$name.key"
    openssl req -new -key "$name.key" -subj "/CN=$cn" -out "$name.csr"
    ext="$(mktemp)"
    printf 'basicConstraints=critical,CA:FALSE\nkeyUsage=critical,digitalSignature\nextendedKeyUsage=%s\nsubjectAltName=%s\n' \
        "$eku" "$san" > "$ext"
    openssl x509 -req -in "$name.csr" -CA ca.pem -CAkey ca.key -CAcreateserial -days "$DAYS" -sha256 \
        -extfile "$ext" -out "$name.pem" 2>/dev/null
    rm -f "$name.csr" "$ext"
    chmod 0644 "$name.pem"
}

sign router router "$(IFS=,; echo "${SANS[*]}")" serverAuth
echo "router certificate: $OUT/router.pem (${SANS[*]})"
for s in "${SERVICES[@]}"; do
    case "$s" in *[!A-Za-z0-9_-]*|"") echo "gen-certs.sh: invalid service name '$s'" >&2; exit 2 ;; esac
    sign "$s" "$s" "DNS:$s" clientAuth
done
chmod 0644 ca.pem
echo "client certificates (CN = service): ${SERVICES[*]} in $OUT"
