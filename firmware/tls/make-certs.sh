#!/usr/bin/env bash
# Horizon Nav TLS provisioning: a private CA, the device router's certificate and the client
# certificates whose common names the router's access control knows (firmware/zenoh/).
#
#   make-certs.sh ca      DIR                      -> DIR/ca.pem, DIR/ca.key
#   make-certs.sh device  DIR NAME [DNS|IP ...]    -> DIR/NAME.pem, DIR/NAME.key (server + client)
#   make-certs.sh client  DIR COMMON_NAME          -> DIR/COMMON_NAME.pem, .key (client only)
#
# Keys are ECDSA P-256 (PKCS#8 PEM, what rustls in Zenoh reads), written 0600. Keep ca.key off
# the device: only ca.pem, the device's own pair go to /etc/horizon-nav/tls/ (see README.md).
set -euo pipefail
umask 077

CA_DAYS=${CA_DAYS:-3650}
LEAF_DAYS=${LEAF_DAYS:-825}

die() { echo "make-certs.sh: $*" >&2; exit 2; }
usage() { sed -n '2,11p' "$0" | sed 's/^# \{0,1\}//'; exit 2; }

command -v openssl >/dev/null || die "openssl not found (Debian: apt install openssl)"

new_key() { openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$1"; }

# A leaf certificate signed by DIR/ca.pem: sign DIR NAME CN EXTENSIONS
sign() {
  local dir=$1 name=$2 cn=$3 ext=$4 tmp
  [[ -f $dir/ca.pem && -f $dir/ca.key ]] || die "$dir/ca.pem and ca.key missing: run 'ca' first"
  tmp=$(mktemp -d)
  trap 'rm -rf "$tmp"' RETURN
  new_key "$dir/$name.key"
  openssl req -new -key "$dir/$name.key" -subj "/O=Horizon Nav/CN=$cn" -out "$tmp/req.csr"
  printf '%s\n' "$ext" >"$tmp/ext.cnf"
  # A random positive 127-bit serial: no serial file to keep next to the CA.
  openssl x509 -req -in "$tmp/req.csr" -CA "$dir/ca.pem" -CAkey "$dir/ca.key" \
    -set_serial "0x7$(openssl rand -hex 15)" -days "$LEAF_DAYS" -sha256 \
    -extfile "$tmp/ext.cnf" -out "$dir/$name.pem" 2>/dev/null
  chmod 0644 "$dir/$name.pem"
  echo "$dir/$name.pem: CN=$cn, signed by $(openssl x509 -in "$dir/ca.pem" -noout -subject)"
}

[[ $# -ge 2 ]] || usage
cmd=$1 dir=$2
shift 2
mkdir -p "$dir"

case $cmd in
  ca)
    [[ ! -e $dir/ca.key ]] || die "$dir/ca.key exists: refusing to replace a CA"
    new_key "$dir/ca.key"
    openssl req -new -x509 -key "$dir/ca.key" -subj "/O=Horizon Nav/CN=Horizon Nav CA" \
      -days "$CA_DAYS" -sha256 \
      -addext "basicConstraints=critical,CA:TRUE,pathlen:0" \
      -addext "keyUsage=critical,keyCertSign,cRLSign" -out "$dir/ca.pem"
    chmod 0644 "$dir/ca.pem"
    echo "$dir/ca.pem: new CA"
    ;;
  device)
    [[ $# -ge 1 ]] || usage
    name=$1
    shift
    # The ground station checks the router's name: the host name, NAME.local (mDNS) and any
    # extra DNS names or IP addresses given.
    sans="DNS:$name,DNS:$name.local"
    for san in "$@"; do
      if [[ $san =~ ^[0-9.]+$ || $san == *:* ]]; then sans+=",IP:$san"; else sans+=",DNS:$san"; fi
    done
    sign "$dir" "$name" "$name" "basicConstraints=critical,CA:FALSE
keyUsage=critical,digitalSignature
extendedKeyUsage=serverAuth,clientAuth
subjectAltName=$sans"
    ;;
  client)
    [[ $# -eq 1 ]] || usage
    [[ $1 =~ ^[A-Za-z0-9._-]+$ ]] || die "common name '$1': use letters, digits, . _ -"
    sign "$dir" "$1" "$1" "basicConstraints=critical,CA:FALSE
keyUsage=critical,digitalSignature
extendedKeyUsage=clientAuth"
    ;;
  *) usage ;;
esac
