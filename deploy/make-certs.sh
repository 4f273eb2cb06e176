#!/usr/bin/env bash
# Make a private CA and one certificate per AURA service for Zenoh's TLS links (mTLS).
#
#   deploy/make-certs.sh OUTDIR [NAME ...]
#
# Each NAME becomes a certificate's common name (CN), which the router's access control matches
# (deploy/zenoh/router.json5). NAME defaults to the identities of deploy/zenoh: router, vehicle
# (telemetry, twin, detector), topside (agent_a), agent_b, memory and operator. The router's
# certificate also carries the names and addresses that clients dial, because a client checks the
# router against them: ROUTER_HOSTS, comma-separated, default localhost,127.0.0.1,192.168.2.2.
# An existing CA in OUTDIR is reused, so certificates can be added later for a new operator laptop.
set -euo pipefail

usage() { awk 'NR > 1 && /^#/ { sub(/^# ?/, ""); print; next } NR > 1 { exit }' "$0"; }
if [[ "${1:-}" == "-h" || "${1:-}" == "--help" ]]; then
    usage
    exit 0
fi
if [[ $# -lt 1 ]]; then
    usage >&2
    exit 2
fi
out=$1
shift
names=("$@")
if [[ ${#names[@]} -eq 0 ]]; then
    names=(router vehicle topside agent_b memory operator)
fi
days=${DAYS:-825}
router_hosts=${ROUTER_HOSTS:-localhost,127.0.0.1,192.168.2.2}

for name in "${names[@]}"; do
    if [[ ! $name =~ ^[A-Za-z0-9_.-]+$ ]]; then
        echo "make-certs: '$name' is not a usable common name" >&2
        exit 1
    fi
done

mkdir -p "$out"
umask 077

if [[ ! -f "$out/ca.key" ]]; then
    openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$out/ca.key"
    openssl req -x509 -new -key "$out/ca.key" -sha256 -days "$days" -subj "/CN=aura-ca" \
        -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign" \
        -out "$out/ca.pem"
fi

san_list() {
    # "localhost,127.0.0.1" -> "DNS:localhost,IP:127.0.0.1"
    local item result=""
    IFS=',' read -ra items <<<"$1"
    for item in "${items[@]}"; do
        if [[ $item =~ ^[0-9.]+$ || $item == *:* ]]; then
            result+="${result:+,}IP:$item"
        else
            result+="${result:+,}DNS:$item"
        fi
    done
    printf '%s' "$result"
}

for name in "${names[@]}"; do
    if [[ $name == router ]]; then
        san="$(san_list "$router_hosts")"
    else
        # The same certificate may serve a listener (a session in peer mode), so it names a host too.
        san="DNS:${name//_/-}"
    fi
    openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$out/$name.key"
    ext=$(mktemp)
    printf 'basicConstraints=critical,CA:FALSE\nkeyUsage=critical,digitalSignature\nextendedKeyUsage=serverAuth,clientAuth\nsubjectAltName=%s\n' \
        "$san" >"$ext"
    openssl req -new -key "$out/$name.key" -subj "/CN=$name" -out "$out/$name.csr"
    openssl x509 -req -in "$out/$name.csr" -CA "$out/ca.pem" -CAkey "$out/ca.key" -CAcreateserial \
        -sha256 -days "$days" -extfile "$ext" -out "$out/$name.pem" 2>/dev/null
    rm -f "$out/$name.csr" "$ext"
    echo "$out/$name.pem (CN=$name, $san)"
done
chmod 644 "$out"/*.pem
