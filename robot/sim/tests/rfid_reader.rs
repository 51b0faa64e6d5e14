//! The LLRP client against the simulated reader over TCP on loopback.

use std::io::{Read, Write};
use std::net::TcpStream;
use std::time::Duration;

use homeseek_rfid::client::{LlrpClient, RfidError};
use homeseek_rfid::llrp::{msg, status, LlrpError, Message};
use homeseek_sim::devices::rfid::{SimReader, SimTag};

const T: Duration = Duration::from_secs(3);

fn book() -> SimTag {
    SimTag {
        epc: vec![0xE2, 0x00, 0x68, 0x11, 0, 0, 0, 0, 0, 0, 0, 0x2A],
        rssi_dbm: -58,
    }
}

#[test]
fn an_inventory_reports_the_tags_in_range() {
    let reader = SimReader::start("127.0.0.1:0", 0.0, 1).unwrap();
    let mut c = LlrpClient::connect(reader.addr(), T).unwrap();
    c.start_inventory(1, 50).unwrap();
    assert!(c.next_report(T).unwrap().is_empty(), "nothing in range yet");
    reader.set_in_range(vec![book()]);
    let mut seen = None;
    for _ in 0..20 {
        let r = c.next_report(T).unwrap();
        if let Some(t) = r.into_iter().next() {
            seen = Some(t);
            break;
        }
    }
    let t = seen.expect("the book's tag is read");
    assert_eq!(t.epc, book().epc);
    assert_eq!(t.rssi_dbm, Some(-58));
    assert_eq!(t.antenna, Some(1));
    c.stop_inventory(1).unwrap();
    c.close().unwrap();
}

#[test]
fn misses_follow_the_miss_probability() {
    let reader = SimReader::start("127.0.0.1:0", 0.5, 7).unwrap();
    reader.set_in_range(vec![book()]);
    let mut c = LlrpClient::connect(reader.addr(), T).unwrap();
    c.start_inventory(3, 10).unwrap();
    let rounds = 200;
    let reads: usize = (0..rounds).map(|_| c.next_report(T).unwrap().len()).sum();
    assert!(
        (60..=140).contains(&reads),
        "{reads} reads in {rounds} rounds at 50 % misses"
    );
}

#[test]
fn the_reader_refuses_bad_requests_and_keeps_serving() {
    let reader = SimReader::start("127.0.0.1:0", 0.0, 1).unwrap();
    let mut raw = TcpStream::connect(reader.addr()).unwrap();
    raw.set_read_timeout(Some(T)).unwrap();
    let read_msg = |s: &mut TcpStream| {
        let mut h = [0u8; 10];
        s.read_exact(&mut h).unwrap();
        let (kind, len, id) = Message::header(&h).unwrap();
        let mut body = vec![0u8; len - 10];
        s.read_exact(&mut body).unwrap();
        Message { kind, id, body }
    };
    assert_eq!(read_msg(&mut raw).kind, msg::READER_EVENT_NOTIFICATION);
    // Start a ROSpec that was never added: refused with a status.
    raw.write_all(
        &Message {
            kind: msg::START_ROSPEC,
            id: 9,
            body: 5u32.to_be_bytes().to_vec(),
        }
        .encode(),
    )
    .unwrap();
    let m = read_msg(&mut raw);
    assert_eq!((m.kind, m.id), (msg::START_ROSPEC_RESPONSE, 9));
    assert_eq!(status(&m.body).unwrap().0, 101);
    // An unsupported message type.
    raw.write_all(
        &Message {
            kind: 999,
            id: 10,
            body: vec![],
        }
        .encode(),
    )
    .unwrap();
    let m = read_msg(&mut raw);
    assert_eq!((m.kind, m.id), (msg::ERROR_MESSAGE, 10));
    // A malformed ROSpec.
    raw.write_all(
        &Message {
            kind: msg::ADD_ROSPEC,
            id: 11,
            body: vec![0x00, 0xB1, 0x00, 0x05, 0x00],
        }
        .encode(),
    )
    .unwrap();
    assert_eq!(status(&read_msg(&mut raw).body).unwrap().0, 100);
    drop(raw);
    // And a well-behaved client still gets served.
    let mut c = LlrpClient::connect(reader.addr(), T).unwrap();
    c.start_inventory(1, 20).unwrap();
    assert!(reader.errors() >= 1);
    match c.start_inventory(0, 20) {
        Err(RfidError::Llrp(LlrpError::Malformed { what, .. })) => assert_eq!(what, "ROSpecID"),
        other => panic!("{other:?}"),
    }
}

#[test]
fn a_reader_that_never_speaks_times_out() {
    let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    match LlrpClient::connect(l.local_addr().unwrap(), Duration::from_millis(200)) {
        Err(RfidError::Timeout { what, .. }) => assert_eq!(what, "connection event"),
        Err(e) => panic!("{e}"),
        Ok(_) => panic!("connected to a silent reader"),
    }
}
