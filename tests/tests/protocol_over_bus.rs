//! Every message type crosses the bus intact between two sessions linked over TCP on loopback,
//! each on the topic docs/design.md gives it.

use std::time::Duration;

use vca_bus::{Bus, BusConfig, Topic, topics};
use vca_protocol::{AnyMessage, Message, sample};

async fn send_and_receive<M: Message>(a: &Bus, b: &Bus, topic: Topic<M>, msg: M) {
    let sub = b.subscriber(topic.clone()).unwrap();
    let publisher = a.publisher(topic).unwrap();
    assert!(
        publisher
            .wait_for_subscribers(Duration::from_secs(10))
            .await
            .unwrap(),
        "no subscriber matched {}",
        publisher.key()
    );
    publisher.put(&msg).await.unwrap();
    let got = tokio::time::timeout(Duration::from_secs(10), sub.recv())
        .await
        .expect("timed out")
        .unwrap();
    assert_eq!(got.msg, msg, "{}", M::DEF.name);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_message_type_crosses_on_its_topic() {
    let endpoint = vca_tests::loopback_endpoint();
    let a = Bus::open(
        &BusConfig::loopback("bench_pair", std::slice::from_ref(&endpoint), &[]).unwrap(),
    )
    .await
    .unwrap();
    let b = Bus::open(&BusConfig::loopback("bench_pair", &[], &[endpoint]).unwrap())
        .await
        .unwrap();
    let k = a.keys().clone();
    for msg in sample::all() {
        match msg {
            AnyMessage::Image(m) => {
                send_and_receive(&a, &b, topics::camera_raw(&k, "head").unwrap(), m).await
            }
            AnyMessage::CompressedImage(m) => {
                send_and_receive(
                    &a,
                    &b,
                    topics::camera_compressed(&k, "wrist_left").unwrap(),
                    m,
                )
                .await
            }
            AnyMessage::JointState(m) => send_and_receive(&a, &b, topics::joints(&k), m).await,
            AnyMessage::Proprio(m) => send_and_receive(&a, &b, topics::proprio(&k), m).await,
            AnyMessage::Action(m) => send_and_receive(&a, &b, topics::action(&k), m).await,
            AnyMessage::ActionChunk(m) => send_and_receive(&a, &b, topics::chunk(&k), m).await,
            AnyMessage::Prompt(m) => send_and_receive(&a, &b, topics::prompt(&k), m).await,
            AnyMessage::Masks(m) => send_and_receive(&a, &b, topics::masks(&k), m).await,
            AnyMessage::RtStatus(m) => send_and_receive(&a, &b, topics::status(&k), m).await,
            AnyMessage::OperatorCommand(m) => {
                send_and_receive(&a, &b, topics::command(&k), m).await
            }
            AnyMessage::WorkerHealth(m) => {
                send_and_receive(&a, &b, topics::worker_health(&k), m).await
            }
        }
    }
    a.close().await.unwrap();
    b.close().await.unwrap();
}
