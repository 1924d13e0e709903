//! Regression (found by the soak: `vca-sim-drives` behind a UDP CAN hub that duplicates 1 % of
//! frames): a duplicated or late SDO response of the previous transfer arrived while the next
//! transfer waited for its initiate response, and the client failed that transfer with
//! "response for another object", so the drive start-up of vca-rt failed. Such a response is
//! now ignored; the transfer completes on its own response.

use vca_hw_drivers::canopen::sdo::{Response, SdoDone};
use vca_hw_drivers::canopen::{NodeId, ObjectAddr, SdoClient};

fn client() -> SdoClient {
    SdoClient::new(NodeId::new(1).unwrap(), 10_000_000, 2)
}

#[test]
fn a_duplicated_download_response_of_the_previous_object_is_ignored() {
    let mut c = client();
    let (a, b) = (ObjectAddr::new(0x1a00, 0), ObjectAddr::new(0x1a00, 1));
    let answer_a = Response::InitiateDownload { addr: a }.encode();
    c.start_download(a, &[0], 0).unwrap();
    assert_eq!(c.on_response(&answer_a, 1), None);
    assert_eq!(c.take_outcome(), Some(Ok(SdoDone::Downloaded(a))));

    c.start_download(b, &[0x10, 0, 0x64, 0x60], 2).unwrap();
    // The duplicate of a's answer: no frame, no outcome, still waiting.
    assert_eq!(c.on_response(&answer_a, 3), None);
    assert!(c.is_busy());
    assert_eq!(c.take_outcome(), None);
    // b's own answer completes it.
    assert_eq!(
        c.on_response(&Response::InitiateDownload { addr: b }.encode(), 4),
        None
    );
    assert_eq!(c.take_outcome(), Some(Ok(SdoDone::Downloaded(b))));
}

#[test]
fn a_late_answer_of_the_other_kind_is_ignored_and_the_timeout_still_applies() {
    let mut c = client();
    let (a, b) = (ObjectAddr::new(0x6041, 0), ObjectAddr::new(0x1008, 0));
    c.start_upload(b, 0).unwrap();
    // A late download answer (of an earlier transfer to a) while the upload of b waits.
    assert_eq!(
        c.on_response(&Response::InitiateDownload { addr: a }.encode(), 1),
        None
    );
    assert!(c.is_busy());
    // It did not count as an answer: the timeout (10 ms from the start) retries.
    let retry = c.on_tick(10_000_001).expect("a retry after the timeout");
    assert_eq!(retry.id().as_raw(), 0x601);
    let value = Response::InitiateUpload {
        addr: b,
        expedited: true,
        size: Some(2),
        data: [b'o', b'k', 0, 0],
    };
    assert_eq!(c.on_response(&value.encode(), 10_000_002), None);
    assert_eq!(c.take_outcome(), Some(Ok(SdoDone::Uploaded(b, 2))));
    assert_eq!(c.data(), b"ok");
}
