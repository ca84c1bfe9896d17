//! Who may read the live view: its operator only.
//!
//! Three checks, each of which alone defeats one way in:
//! - the **token** (`?token=` on the page and the socket): another user of the machine, or a
//!   script that guesses the port, has no token;
//! - the **Host** header must name the bound address, `localhost`, or a name the operator
//!   allowed: a DNS-rebinding page reaches `127.0.0.1` under its own name and is refused;
//! - the WebSocket's **Origin**, which browsers always send, must be the served page's own
//!   (`http://` + the request's Host): another site's page cannot open the socket even with a
//!   leaked port. A client that sends no Origin is not a browser page and still needs the token.

use std::net::{IpAddr, SocketAddr};

use axum::http::{header, HeaderMap, Uri};

/// Bytes of randomness in a generated token (128 bits, as hex).
const TOKEN_BYTES: usize = 16;

/// How the view is opened to its operator.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Access {
    /// The token every request must carry (`None`: none asked; only allowed on loopback, which
    /// [`Access::checked`] enforces).
    pub token: Option<String>,
    /// Host names besides the bound address and `localhost` that the `Host` header may give
    /// (e.g. the robot's name on the local network).
    pub host_names: Vec<String>,
}

/// Why an access setting or a request was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum AccessError {
    /// A view without a token on an address others can reach.
    #[error("--serve-no-token needs a loopback address (127.0.0.1 or [::1]); {0} is reachable from other machines")]
    NoTokenBeyondLoopback(SocketAddr),
    /// A token that cannot travel in a URL unescaped.
    #[error("--serve-token must be 16-128 characters of A-Z, a-z, 0-9, '-' or '_'")]
    BadToken,
    /// The system's random source failed.
    #[error("--serve: no random token: {0}")]
    Random(String),
    /// The request had no token, or another one.
    #[error("missing or wrong token")]
    Token,
    /// The Host header names no address of this server.
    #[error("host `{0}` is not this server's")]
    Host(String),
    /// The WebSocket was opened by another site's page.
    #[error("origin `{0}` is not the view's")]
    Origin(String),
    /// The browser says another site's page made the request (an image or script embedded in
    /// it), though it sent no Origin.
    #[error("the request came from another site's page (Sec-Fetch-Site: {0})")]
    FetchSite(String),
    /// A host name the server is to answer to is not a host name.
    #[error("--serve-host `{0}` is not a host name (letters, digits, '-' and '.') or an address")]
    BadHostName(String),
}

impl Access {
    /// A fresh random token.
    pub fn random_token() -> Result<String, AccessError> {
        let mut bytes = [0u8; TOKEN_BYTES];
        getrandom::fill(&mut bytes).map_err(|e| AccessError::Random(e.to_string()))?;
        Ok(bytes.iter().map(|b| format!("{b:02x}")).collect())
    }

    /// The access for a view bound at `addr`: `token` as given (checked), else a random one
    /// unless `no_token`, which only loopback allows.
    pub fn checked(addr: SocketAddr, token: Option<String>, no_token: bool, host_names: Vec<String>) -> Result<Self, AccessError> {
        let token = match (token, no_token) {
            (_, true) if !addr.ip().is_loopback() => return Err(AccessError::NoTokenBeyondLoopback(addr)),
            (_, true) => None,
            (Some(t), false) => {
                let ok = (16..=128).contains(&t.len()) && t.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_');
                if !ok {
                    return Err(AccessError::BadToken);
                }
                Some(t)
            }
            (None, false) => Some(Self::random_token()?),
        };
        let name_ok = |n: &str| {
            n.parse::<IpAddr>().is_ok()
                || (!n.is_empty()
                    && n.len() <= 253
                    && n.split('.').all(|l| {
                        !l.is_empty() && l.len() <= 63 && !l.starts_with('-') && l.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'-')
                    }))
        };
        if let Some(bad) = host_names.iter().find(|n| !name_ok(n)) {
            return Err(AccessError::BadHostName(bad.chars().take(80).collect()));
        }
        Ok(Self { token, host_names })
    }

    /// The checker of a server bound at `bound` (the port it really got).
    pub(crate) fn checker(&self, bound: SocketAddr) -> Checker {
        Checker { access: self.clone(), bound }
    }
}

/// [`Access`] with the address it guards.
#[derive(Debug, Clone)]
pub(crate) struct Checker {
    access: Access,
    bound: SocketAddr,
}

/// The `host:port` form of an address as a URL writes it (IPv6 in brackets).
fn host_port(ip: IpAddr, port: u16) -> String {
    SocketAddr::new(ip, port).to_string()
}

/// Splits a Host header into its name and port (`[::1]:80` -> (`::1`, 80)). A Host without a
/// port means http's default, 80 (RFC 9110, 7.2): browsers leave it out for a page on port 80.
fn split_host(host: &str) -> Option<(&str, u16)> {
    const HTTP_PORT: u16 = 80;
    if let Some(rest) = host.strip_prefix('[') {
        let (name, after) = rest.split_once(']')?;
        let port = match after {
            "" => HTTP_PORT,
            p => p.strip_prefix(':')?.parse().ok()?,
        };
        return Some((name, port));
    }
    match host.rsplit_once(':') {
        Some((name, port)) => Some((name, port.parse().ok()?)),
        None if !host.is_empty() => Some((host, HTTP_PORT)),
        None => None,
    }
}

/// Byte-by-byte comparison whose time does not depend on where the first difference is.
fn same_secret(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

impl Checker {
    /// The URL to open.
    pub(crate) fn url(&self, host: Option<&str>) -> String {
        let host = host.map_or_else(|| host_port(self.bound.ip(), self.bound.port()), |h| format!("{h}:{}", self.bound.port()));
        match &self.access.token {
            Some(t) => format!("http://{host}/?token={t}"),
            None => format!("http://{host}/"),
        }
    }

    /// The URLs to open from another machine (every address of a wildcard bind); none for a
    /// loopback server.
    pub(crate) fn urls_beyond(&self) -> Vec<String> {
        if self.bound.ip().is_loopback() {
            return Vec::new();
        }
        let name = |ip: IpAddr| if ip.is_ipv6() { format!("[{ip}]") } else { ip.to_string() };
        reachable_at(self.bound).into_iter().map(|ip| self.url(Some(&name(ip)))).collect()
    }

    fn token(&self, uri: &Uri) -> Result<(), AccessError> {
        let Some(want) = &self.access.token else { return Ok(()) };
        let given = uri.query().into_iter().flat_map(|q| q.split('&')).find_map(|kv| kv.strip_prefix("token="));
        match given {
            Some(t) if same_secret(t.as_bytes(), want.as_bytes()) => Ok(()),
            _ => Err(AccessError::Token),
        }
    }

    /// The request's Host, when it names this server.
    fn host<'h>(&self, headers: &'h HeaderMap) -> Result<&'h str, AccessError> {
        let host = headers.get(header::HOST).and_then(|h| h.to_str().ok()).unwrap_or("");
        let refused = || AccessError::Host(host.chars().take(80).collect());
        let (name, port) = split_host(host).ok_or_else(refused)?;
        if port != self.bound.port() {
            return Err(refused());
        }
        let ours = match name.parse::<IpAddr>() {
            // An address literal cannot be a rebound name; a wildcard bind answers on them all.
            Ok(ip) => ip == self.bound.ip() || self.bound.ip().is_unspecified() || (ip.is_loopback() && self.bound.ip().is_loopback()),
            Err(_) => name.eq_ignore_ascii_case("localhost") || self.access.host_names.iter().any(|n| n.eq_ignore_ascii_case(name)),
        };
        ours.then_some(host).ok_or_else(refused)
    }

    /// `GET /`.
    pub(crate) fn page(&self, uri: &Uri, headers: &HeaderMap) -> Result<(), AccessError> {
        self.host(headers)?;
        self.token(uri)
    }

    /// `GET /ws` (the upgrade), and every request the page itself makes (frames, saves).
    pub(crate) fn socket(&self, uri: &Uri, headers: &HeaderMap) -> Result<(), AccessError> {
        let host = self.host(headers)?;
        // The page's own requests are same-origin; another page embedding a frame is not, even
        // with no token to guess (`--serve-no-token`) and no Origin sent (an <img>).
        if let Some(site) = headers.get("sec-fetch-site") {
            let site = site.to_str().unwrap_or("");
            if !(site.eq_ignore_ascii_case("same-origin") || site.eq_ignore_ascii_case("none")) {
                return Err(AccessError::FetchSite(site.chars().take(40).collect()));
            }
        }
        if let Some(origin) = headers.get(header::ORIGIN) {
            let origin = origin.to_str().unwrap_or("");
            if !origin.eq_ignore_ascii_case(&format!("http://{host}")) {
                return Err(AccessError::Origin(origin.chars().take(80).collect()));
            }
        }
        self.token(uri)
    }
}

/// The addresses of this machine's interfaces (loopback last), for the URLs a view bound to a
/// wildcard address can be opened at. Empty where the system does not say.
pub fn machine_addresses() -> Vec<IpAddr> {
    let mut out = Vec::new();
    let mut list: *mut libc::ifaddrs = std::ptr::null_mut();
    // SAFETY: getifaddrs fills `list` with a linked list that we only read, then free once.
    if unsafe { libc::getifaddrs(&mut list) } != 0 {
        return out;
    }
    let mut at = list;
    while !at.is_null() {
        // SAFETY: `at` is a node of the list getifaddrs returned, not yet freed.
        let node = unsafe { &*at };
        if !node.ifa_addr.is_null() {
            // SAFETY: ifa_addr points at a sockaddr whose family says its real type.
            let family = i32::from(unsafe { (*node.ifa_addr).sa_family });
            if family == libc::AF_INET {
                // SAFETY: an AF_INET address is a sockaddr_in.
                let a = unsafe { &*(node.ifa_addr as *const libc::sockaddr_in) };
                out.push(IpAddr::from(u32::from_be(a.sin_addr.s_addr).to_be_bytes()));
            } else if family == libc::AF_INET6 {
                // SAFETY: an AF_INET6 address is a sockaddr_in6.
                let a = unsafe { &*(node.ifa_addr as *const libc::sockaddr_in6) };
                let ip = std::net::Ipv6Addr::from(a.sin6_addr.s6_addr);
                // Link-local addresses need a zone in a URL, which browsers refuse.
                if (ip.segments()[0] & 0xffc0) != 0xfe80 {
                    out.push(IpAddr::V6(ip));
                }
            }
        }
        at = node.ifa_next;
    }
    // SAFETY: the list getifaddrs allocated, freed once.
    unsafe { libc::freeifaddrs(list) };
    out.sort_by_key(|ip| (ip.is_loopback(), ip.is_ipv6()));
    out.dedup();
    out
}

/// The URLs a view bound at `bound` can be opened at from elsewhere: its address, or for a
/// wildcard bind every address of the machine's of the same family.
pub(crate) fn reachable_at(bound: SocketAddr) -> Vec<IpAddr> {
    if !bound.ip().is_unspecified() {
        return vec![bound.ip()];
    }
    machine_addresses().into_iter().filter(|ip| !ip.is_loopback() && (ip.is_ipv6() == bound.is_ipv6() || bound.is_ipv6())).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use axum::http::HeaderValue;

    fn headers(host: &str, origin: Option<&str>) -> HeaderMap {
        let mut h = HeaderMap::new();
        h.insert(header::HOST, HeaderValue::from_str(host).unwrap());
        if let Some(o) = origin {
            h.insert(header::ORIGIN, HeaderValue::from_str(o).unwrap());
        }
        h
    }

    fn checker(bound: &str, names: &[&str]) -> Checker {
        let access = Access { token: Some("a".repeat(32)), host_names: names.iter().map(|n| n.to_string()).collect() };
        access.checker(bound.parse().unwrap())
    }

    #[test]
    fn another_sites_embedded_request_is_refused_without_a_token_too() {
        let c = Access::checked("127.0.0.1:8080".parse().unwrap(), None, true, vec![]).unwrap().checker("127.0.0.1:8080".parse().unwrap());
        let uri: Uri = "/api/frame?id=s&frame=1".parse().unwrap();
        let mut h = headers("127.0.0.1:8080", None);
        assert_eq!(c.socket(&uri, &h), Ok(()), "no Sec-Fetch-Site (curl): the token alone decides");
        for (site, ok) in [("same-origin", true), ("none", true), ("cross-site", false), ("same-site", false)] {
            h.insert("sec-fetch-site", HeaderValue::from_static(site));
            assert_eq!(c.socket(&uri, &h).is_ok(), ok, "{site}");
        }
    }

    #[test]
    fn token_host_and_origin_are_each_required() {
        let c = checker("127.0.0.1:8080", &[]);
        let good: Uri = format!("/ws?token={}", "a".repeat(32)).parse().unwrap();
        let same = Some("http://127.0.0.1:8080");
        assert_eq!(c.socket(&good, &headers("127.0.0.1:8080", same)), Ok(()));
        assert_eq!(c.socket(&good, &headers("localhost:8080", Some("http://localhost:8080"))), Ok(()));
        assert_eq!(c.socket(&good, &headers("127.0.0.1:8080", None)), Ok(()), "no Origin: not a page; the token is enough");
        assert_eq!(c.socket(&"/ws".parse().unwrap(), &headers("127.0.0.1:8080", same)), Err(AccessError::Token));
        let wrong: Uri = format!("/ws?x=1&token={}b", "a".repeat(31)).parse().unwrap();
        assert_eq!(c.socket(&wrong, &headers("127.0.0.1:8080", same)), Err(AccessError::Token));
        assert_eq!(c.socket(&good, &headers("evil.example:8080", None)), Err(AccessError::Host("evil.example:8080".into())));
        assert_eq!(c.socket(&good, &headers("127.0.0.1:9999", same)), Err(AccessError::Host("127.0.0.1:9999".into())));
        assert!(matches!(c.socket(&good, &headers("127.0.0.1:8080", Some("http://evil.example"))), Err(AccessError::Origin(_))));
        // The page of the same host on another port is another origin.
        assert!(matches!(c.socket(&good, &headers("127.0.0.1:8080", Some("http://127.0.0.1:8081"))), Err(AccessError::Origin(_))));
        assert_eq!(c.page(&"/?token=aaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaa".parse().unwrap(), &headers("127.0.0.1:8080", None)), Ok(()));
        assert_eq!(c.page(&"/".parse().unwrap(), &headers("127.0.0.1:8080", None)), Err(AccessError::Token));
    }

    #[test]
    fn hosts_allowed_by_name_and_wildcard_binds() {
        let c = checker("0.0.0.0:80", &["robot.local"]);
        let good: Uri = format!("/?token={}", "a".repeat(32)).parse().unwrap();
        assert_eq!(c.page(&good, &headers("192.168.1.7:80", None)), Ok(()), "any address literal of a wildcard bind");
        assert_eq!(c.page(&good, &headers("ROBOT.local:80", None)), Ok(()));
        assert!(c.page(&good, &headers("other.local:80", None)).is_err());
        let v6 = checker("[::1]:81", &[]);
        assert_eq!(v6.page(&good, &headers("[::1]:81", None)), Ok(()));
        assert!(v6.page(&good, &headers("[::2]:81", None)).is_err());
        assert!(v6.page(&good, &headers("", None)).is_err(), "no Host");
    }

    #[test]
    fn a_host_without_a_port_is_port_80_as_browsers_send_it() {
        let good: Uri = format!("/ws?token={}", "a".repeat(32)).parse().unwrap();
        let c = checker("127.0.0.1:80", &[]);
        assert_eq!(c.socket(&good, &headers("127.0.0.1", Some("http://127.0.0.1"))), Ok(()));
        assert_eq!(c.socket(&good, &headers("localhost", Some("http://localhost"))), Ok(()));
        assert_eq!(c.page(&good, &headers("127.0.0.1:80", None)), Ok(()));
        let v6 = checker("[::1]:80", &[]);
        assert_eq!(v6.page(&good, &headers("[::1]", None)), Ok(()));
        assert!(v6.page(&good, &headers("[::1]x", None)).is_err());
        // On any other port a Host without one names another server.
        let c = checker("127.0.0.1:8080", &[]);
        assert_eq!(c.page(&good, &headers("127.0.0.1", None)), Err(AccessError::Host("127.0.0.1".into())));
    }

    #[test]
    fn tokens_are_random_checked_and_loopback_alone_may_go_without() {
        let (a, b) = (Access::random_token().unwrap(), Access::random_token().unwrap());
        assert_ne!(a, b);
        assert_eq!(a.len(), 32);
        let lo: SocketAddr = "127.0.0.1:0".parse().unwrap();
        let any: SocketAddr = "0.0.0.0:0".parse().unwrap();
        assert_eq!(Access::checked(lo, None, true, vec![]).unwrap().token, None);
        assert_eq!(Access::checked(any, None, true, vec![]), Err(AccessError::NoTokenBeyondLoopback(any)));
        assert_eq!(Access::checked(lo, Some("short".into()), false, vec![]), Err(AccessError::BadToken));
        assert_eq!(Access::checked(lo, Some("x".repeat(20) + "&y"), false, vec![]), Err(AccessError::BadToken));
        assert_eq!(Access::checked(any, Some("k".repeat(20)), false, vec![]).unwrap().token, Some("k".repeat(20)));
        // Host names are names or addresses.
        assert_eq!(Access::checked(lo, None, false, vec!["a b".into()]), Err(AccessError::BadHostName("a b".into())));
        for bad in ["", "-x.local", "a..b", "x/y", "h:80"] {
            assert!(Access::checked(lo, None, false, vec![bad.into()]).is_err(), "{bad}");
        }
        for good in ["robot.local", "robot-7", "10.0.0.7", "fe80::1"] {
            assert!(Access::checked(lo, None, false, vec![good.into()]).is_ok(), "{good}");
        }
        assert_eq!(checker("[::1]:81", &[]).url(None), format!("http://[::1]:81/?token={}", "a".repeat(32)));
    }
}
