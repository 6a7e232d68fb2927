//! debug
use std::time::Duration;
use host::device::Mcam;
fn main() {
    let variant = std::env::args().nth(1).unwrap_or_default();
    let mut m = Mcam::open("sim?pixels=pattern&cameras=2x2").unwrap();
    let plan = m.plan_for(&host::plan::ModeRequest::preset("230fps").unwrap()).unwrap();
    if variant == "apply" { m.apply(&plan).unwrap(); }
    if variant == "stop" { m.stop().unwrap(); }
    m.start().unwrap();
    let mut s = m.take_stream().unwrap();
    let mut all = Vec::new();
    let t = std::time::Instant::now();
    while t.elapsed() < Duration::from_millis(300) { if let Ok(b) = s.recv(Duration::from_millis(20)) { all.extend_from_slice(&b); } }
    let (pk, st) = fpga_proto::decoder::decode_all(bytes::Bytes::from(all));
    for p in pk.iter().filter(|p| p.header.packet_type == fpga_proto::wire::stream::PacketType::FrameEnd).take(8) {
        println!("{} {} {:?}", p.header.camera, p.header.frame_id, fpga_proto::wire::stream::FrameEnd::parse(&p.payload));
    }
    println!("{st:?}");
    println!("{:?}", m.status().unwrap());
}
