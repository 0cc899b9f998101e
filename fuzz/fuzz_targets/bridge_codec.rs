//! The firmware bridge's codec on arbitrary bytes, as firmware builds it
//! (no_std): open and verify may refuse them but never panic, and whatever
//! verifies under a key re-encodes to the very same bytes (so no two
//! datagrams mean the same message, and nothing decodes that the encoder
//! could not have sent).
//!
//! Random bytes almost never carry a valid tag, so each input is tried
//! twice: as it is, and with its tag replaced by the right one under the
//! key its type and session select (so the fields' checks are fuzzed too).
#![no_main]

use libfuzzer_sys::fuzz_target;
use tactile_firmware_bridge::accept::Acceptor;
use tactile_firmware_bridge::wire::*;

fn key(class: KeyClass, session: u32) -> MacKey {
    let psk = Psk::new([0x42; KEY_LEN]);
    let keys = psk.session_keys(&[1; NONCE_LEN], &[2; NONCE_LEN], session);
    match class {
        KeyClass::Handshake => psk.handshake_key(),
        KeyClass::HostToReceiver => keys.host_to_receiver,
        KeyClass::ReceiverToHost => keys.receiver_to_host,
    }
}

fn check(data: &[u8]) {
    let Ok(sealed) = Message::open(data) else {
        return;
    };
    let key = key(sealed.key_class(), sealed.session());
    if let Ok(m) = sealed.verify(&key) {
        let mut buf = [0u8; MAX_MESSAGE_LEN];
        let n = m.encode(&key, &mut buf).expect("a decoded message encodes");
        assert_eq!(&buf[..n], data);
        assert_eq!(m.key_class(), Ok(sealed.key_class()));
        // The acceptance rules take any header without panicking.
        let mut a = Acceptor::new(25_000_000);
        a.begin(m.header.session);
        let _ = a.accept(&m.header, u64::from_le_bytes([data[0]; 8]), true);
        let _ = a.accept(&m.header, m.header.timestamp_ns, false);
    }
}

fuzz_target!(|data: &[u8]| {
    check(data);
    if let Ok(sealed) = Message::open(data) {
        let mut resealed = [0u8; MAX_MESSAGE_LEN];
        let n = data.len();
        resealed[..n].copy_from_slice(data);
        let tag = key(sealed.key_class(), sealed.session()).tag(&data[..n - TAG_LEN]);
        resealed[n - TAG_LEN..n].copy_from_slice(&tag);
        check(&resealed[..n]);
    }
});
