//! The typed bus end to end: two real processes exchanging chunks, every kind of bad input
//! rejected with a typed, counted error, and the frame QoS keeping only the newest frame.

use std::net::TcpListener;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use vca_bus::{Bus, BusConfig, BusError, Publisher, topics};
use vca_protocol::msg::ActionChunk;
use vca_protocol::{RejectReason, cdr, encode, sample, version};

fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

struct Killed(Child);
impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn chunks_round_trip_between_two_processes() {
    let port = free_port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("robot.toml");
    std::fs::write(
        &config,
        format!("[robot]\nname = \"test_robot\"\n[zenoh]\nconnect = [\"{endpoint}\"]\n"),
    )
    .unwrap();
    let _pong = Killed(
        Command::new(env!("CARGO_BIN_EXE_vca-ping"))
            .arg("--config")
            .arg(&config)
            .arg("--pong")
            .stdin(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let bus = Bus::open(&BusConfig::loopback("test_robot", &[endpoint], &[]).unwrap())
        .await
        .unwrap();
    let pinger = bus.clone();
    let trips = tokio::task::spawn_blocking(move || {
        vca_bus::ping::ping(
            &pinger,
            sample::action_chunk(100, 14),
            300,
            20,
            Duration::from_secs(20),
            Duration::from_secs(5),
        )
    })
    .await
    .unwrap()
    .unwrap();
    assert_eq!(trips.samples_us.len(), 300);
    assert!(trips.samples_us.windows(2).all(|w| w[0] <= w[1]));
    assert!(trips.percentile(50.0) > 0.0);
    bus.close().await.unwrap();
}

async fn loopback_pair() -> (Bus, Bus) {
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let a = Bus::open(&BusConfig::loopback("r1", std::slice::from_ref(&endpoint), &[]).unwrap())
        .await
        .unwrap();
    let b = Bus::open(&BusConfig::loopback("r1", &[], &[endpoint]).unwrap())
        .await
        .unwrap();
    (a, b)
}

async fn linked<M: vca_protocol::Message>(p: &Publisher<M>) {
    assert!(
        p.wait_for_subscribers(Duration::from_secs(10))
            .await
            .unwrap()
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_input_is_rejected_counted_and_never_delivered() {
    let (a, b) = loopback_pair().await;
    let sub = b.subscriber(topics::chunk(b.keys())).unwrap();
    let publisher = a.publisher(topics::chunk(a.keys())).unwrap();
    linked(&publisher).await;

    let good = sample::action_chunk(10, 14);
    let good_bytes = encode(&good).unwrap();
    let tag = version::tag("vca_msgs/msg/ActionChunk");
    let mut nan = good.clone();
    nan.actions[3] = f32::NAN;
    let mut wrong_dim = good.clone();
    wrong_dim.dim = 13;
    let cases: Vec<(Vec<u8>, Vec<u8>, RejectReason)> = vec![
        (
            good_bytes.clone(),
            b"vc\x07\x00vca_msgs/msg/ActionChunk".to_vec(),
            RejectReason::UnknownVersion,
        ),
        (good_bytes.clone(), vec![], RejectReason::UnknownVersion),
        (
            good_bytes.clone(),
            version::tag("vca_msgs/msg/Prompt"),
            RejectReason::WrongType,
        ),
        (
            good_bytes[..good_bytes.len() / 2].to_vec(),
            tag.clone(),
            RejectReason::Malformed,
        ),
        (vec![0xde, 0xad], tag.clone(), RejectReason::Malformed),
        (
            cdr::to_vec(&nan).unwrap(),
            tag.clone(),
            RejectReason::NonFinite,
        ),
        (
            cdr::to_vec(&wrong_dim).unwrap(),
            tag.clone(),
            RejectReason::WrongDimension,
        ),
    ];
    for (payload, attachment, _) in &cases {
        publisher
            .put_raw_for_tests(payload.clone(), attachment.clone())
            .await
            .unwrap();
    }
    publisher.put(&good).await.unwrap();

    for (_, _, reason) in &cases {
        match tokio::time::timeout(Duration::from_secs(10), sub.recv())
            .await
            .unwrap()
        {
            Err(BusError::Rejected { error, key }) => {
                assert_eq!(error.reason(), *reason, "{error}");
                assert_eq!(key, "vca/r1/chunk");
            }
            other => panic!("expected a rejection for {reason}, got {other:?}"),
        }
    }
    // In order, and the subscriber is still usable: the good chunk arrives intact.
    let r = tokio::time::timeout(Duration::from_secs(10), sub.recv())
        .await
        .unwrap()
        .unwrap();
    assert_eq!(r.msg, good);
    assert_eq!(sub.rejected().total(), cases.len() as u64);
    assert_eq!(sub.rejected().get(RejectReason::UnknownVersion), 2);
    assert_eq!(sub.rejected().get(RejectReason::Malformed), 2);

    // Sending an invalid message is refused before it reaches the wire.
    assert!(matches!(
        publisher.put(&nan).await,
        Err(BusError::Encode(_))
    ));
    assert!(sub.try_recv().unwrap().is_none());
    a.close().await.unwrap();
    b.close().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn camera_subscribers_keep_only_the_newest_frame() {
    let (a, b) = loopback_pair().await;
    let sub = b.camera_subscriber("head").unwrap();
    let publisher = a
        .publisher(topics::camera_raw(a.keys(), "head").unwrap())
        .unwrap();
    linked(&publisher).await;
    for i in 0..20u32 {
        let mut frame = sample::image(64, 48);
        frame.header.stamp.nanosec = i;
        publisher.put(&frame).await.unwrap();
    }
    tokio::time::sleep(Duration::from_millis(500)).await;
    let newest = sub.try_recv().unwrap().expect("a frame");
    assert_eq!(newest.msg.header().stamp.nanosec, 19);
    assert!(sub.try_recv().unwrap().is_none());
    a.close().await.unwrap();
    b.close().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn control_topics_deliver_every_message_in_order() {
    let (a, b) = loopback_pair().await;
    let sub = b.subscriber(topics::chunk(b.keys())).unwrap();
    let publisher = a.publisher(topics::chunk(a.keys())).unwrap();
    linked(&publisher).await;
    for seq in 0..200u64 {
        let mut c: ActionChunk = sample::action_chunk(100, 14);
        c.seq = seq;
        publisher.put(&c).await.unwrap();
    }
    for seq in 0..200u64 {
        let r = tokio::time::timeout(Duration::from_secs(10), sub.recv())
            .await
            .unwrap()
            .unwrap();
        assert_eq!(r.msg.seq, seq);
    }
    a.close().await.unwrap();
    b.close().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_undrained_telemetry_subscriber_keeps_the_newest_and_blocks_no_other_topic() {
    let (a, b) = loopback_pair().await;
    // Never drained while 1,000 Proprio arrive (four times its queue).
    let proprio_sub = b.subscriber(topics::proprio(b.keys())).unwrap();
    let chunk_sub = b.subscriber(topics::chunk(b.keys())).unwrap();
    let proprio_pub = a.publisher(topics::proprio(a.keys())).unwrap();
    let chunk_pub = a.publisher(topics::chunk(a.keys())).unwrap();
    linked(&proprio_pub).await;
    linked(&chunk_pub).await;
    let mut proprio = sample::all()
        .into_iter()
        .find_map(|m| match m {
            vca_protocol::AnyMessage::Proprio(p) => Some(p),
            _ => None,
        })
        .unwrap();
    for t in 0..1000u64 {
        proprio.t_obs = t;
        proprio_pub.put(&proprio).await.unwrap();
        if t % 100 == 0 {
            // Pace a little so that the publisher's link queue does not drop them first.
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
    }
    tokio::time::sleep(Duration::from_millis(500)).await;
    // The session still receives the other topic (a blocking FIFO would stall it here).
    chunk_pub.put(&sample::action_chunk(10, 14)).await.unwrap();
    let got = tokio::time::timeout(Duration::from_secs(5), chunk_sub.recv()).await;
    assert!(
        matches!(got, Ok(Ok(_))),
        "a chunk was not delivered while a telemetry queue was full"
    );
    // The telemetry subscriber holds the newest messages, oldest first, up to its queue (a
    // loaded publisher may drop some on the way: its congestion control is Drop). A queue that
    // kept the first 256 would end at 255.
    let mut seen = Vec::new();
    while let Ok(Some(p)) = proprio_sub.try_recv() {
        seen.push(p.msg.t_obs);
    }
    assert!(
        !seen.is_empty() && seen.len() <= 256,
        "{} queued",
        seen.len()
    );
    assert!(
        seen.windows(2).all(|w| w[0] < w[1]),
        "out of order: {seen:?}"
    );
    assert!(
        *seen.last().unwrap() >= 500,
        "the newest were not kept: {seen:?}"
    );
    a.close().await.unwrap();
    b.close().await.unwrap();
}
