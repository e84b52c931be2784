#!/usr/bin/env bash
# The certificates of one lab, for the bridge's QUIC (TLS 1.3) with mutual
# authentication (`launch --listen quic/...`, `serve` and tools' `--connect
# quic/...`, each with --tls-ca, --tls-cert and --tls-key): a CA that signs
# the hosts of one deployment, and a key and a certificate per host whose
# common name is the host's name (what `launch --remote SERVICE@HOST` names).
#
#   deploy/certs.sh [--days N] [--expired] DIR HOST[=ADDR,ADDR...] ...
#
# DIR/ca.pem is the CA's certificate (give it to every host), DIR/ca.key its
# key (keep it off the hosts: it signs new ones), DIR/HOST.pem and
# DIR/HOST.key each host's own. A host's certificate names HOST and every
# ADDR (an IP address or a DNS name): a client checks that the endpoint it
# connects to is one of the listener's names, so the launcher's host lists
# the addresses it listens on (e.g. robot=192.168.1.20). Run it again with
# the same DIR to add hosts: the CA there is kept.
#   --days N     validity of the new host certificates (default 825)
#   --expired    new host certificates that expired yesterday (for tests)
# Needs the openssl command line.
set -euo pipefail
days=825
expired=0
while [ $# -gt 0 ]; do
    case "$1" in
        --days) days="$2"; shift 2 ;;
        --expired) expired=1; shift ;;
        -h|--help) sed -n '2,/^set -euo/p' "$0" | sed '$d; s/^# \{0,1\}//'; exit 0 ;;
        --) shift; break ;;
        -*) echo "certs.sh: unknown option $1 (see --help)" >&2; exit 2 ;;
        *) break ;;
    esac
done
if [ $# -lt 2 ]; then
    echo "usage: deploy/certs.sh [--days N] [--expired] DIR HOST[=ADDR,ADDR...] ..." >&2
    exit 2
fi
case "$days" in
    ''|*[!0-9]*) echo "certs.sh: --days wants a whole number of days, not '$days'" >&2; exit 2 ;;
esac
command -v openssl > /dev/null || { echo "certs.sh: needs the openssl command (apt-get install openssl)" >&2; exit 2; }
dir="$1"
shift
mkdir -p "$dir"
chmod 700 "$dir"
umask 077
state="$dir/.ca"
mkdir -p "$state/new"
[ -f "$state/index.txt" ] || : > "$state/index.txt"
[ -f "$state/serial" ] || openssl rand -hex 16 > "$state/serial"
cat > "$state/ca.cnf" <<EOF
[ ca ]
default_ca = lab
[ lab ]
dir = $state
database = \$dir/index.txt
new_certs_dir = \$dir/new
serial = \$dir/serial
default_md = sha256
policy = any
copy_extensions = copy
unique_subject = no
[ any ]
commonName = supplied
[ host ]
basicConstraints = critical, CA:FALSE
keyUsage = critical, digitalSignature, keyEncipherment
extendedKeyUsage = serverAuth, clientAuth
EOF

if [ ! -f "$dir/ca.pem" ]; then
    openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$dir/ca.key" 2> /dev/null
    openssl req -x509 -new -key "$dir/ca.key" -sha256 -days 3650 -subj "/CN=anticipate lab CA $(date -u +%Y-%m-%d)" \
        -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign" \
        -out "$dir/ca.pem" 2> /dev/null
    echo "certs.sh: made the lab's CA: $dir/ca.pem (keep $dir/ca.key off the hosts)"
fi

if [ "$expired" = 1 ]; then
    start=$(date -u -d '2 days ago' +%Y%m%d%H%M%SZ)
    end=$(date -u -d '1 day ago' +%Y%m%d%H%M%SZ)
else
    start=$(date -u -d '1 hour ago' +%Y%m%d%H%M%SZ)
    end=$(date -u -d "$days days" +%Y%m%d%H%M%SZ)
fi
for spec in "$@"; do
    host="${spec%%=*}"
    addrs=""
    [ "$host" != "$spec" ] && addrs="${spec#*=}"
    case "$host" in
        ''|*[!A-Za-z0-9._-]*) echo "certs.sh: '$host' is not a host name (A-Z, a-z, 0-9, '.', '_', '-')" >&2; exit 2 ;;
    esac
    san="DNS:$host"
    IFS=',' read -r -a list <<< "$addrs"
    for a in "${list[@]}"; do
        [ -n "$a" ] || continue
        if [[ "$a" =~ ^[0-9.]+$ || "$a" == *:* ]]; then san="$san,IP:$a"; else san="$san,DNS:$a"; fi
    done
    openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$dir/$host.key" 2> /dev/null
    openssl req -new -key "$dir/$host.key" -subj "/CN=$host" -addext "subjectAltName=$san" \
        -out "$state/$host.csr" 2> /dev/null
    openssl ca -batch -config "$state/ca.cnf" -extensions host -keyfile "$dir/ca.key" -cert "$dir/ca.pem" \
        -startdate "$start" -enddate "$end" -notext -in "$state/$host.csr" -out "$dir/$host.pem" 2> "$state/ca.log" ||
        { cat "$state/ca.log" >&2; exit 1; }
    echo "certs.sh: $dir/$host.pem and $dir/$host.key ($san, until $end)"
done
