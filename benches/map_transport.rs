//! Publish → receive latency of maps from 64 KB to 4 MB: iceoryx2 zero-copy (the publisher
//! loans a shared-memory sample, writes its stamp and sends; the subscriber gets a pointer)
//! against a Unix stream socket (the map's bytes are written and read), side by side in one
//! run. One message in flight at a time; the subscriber busy-polls, so the figure is transport
//! latency, not wake-up latency. Prints p50 / p90 / p99 per size.
//!
//! ```text
//! cargo bench --bench map_transport
//! ```

use std::io::{Read, Write};
use std::os::unix::net::UnixStream;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;

const SAMPLES: usize = 300;

/// A map-sized payload; the first 8 bytes carry the send time.
#[derive(Debug)]
#[repr(C)]
struct Blob<const N: usize> {
    stamp_ns: u64,
    bytes: [u8; N],
}

// SAFETY: plain bytes; the default type name includes N, so each size is its own type.
unsafe impl<const N: usize> ZeroCopySend for Blob<N> {}

fn percentiles(mut v: Vec<u64>) -> (f64, f64, f64) {
    v.sort_unstable();
    let at = |q: f64| v[((v.len() - 1) as f64 * q) as usize] as f64 / 1000.0;
    (at(0.5), at(0.9), at(0.99))
}

fn iceoryx<const N: usize>(epoch: Instant) -> Vec<u64> {
    let name = format!("fitam_bench/blob_{N}_{}", std::process::id());
    let node = NodeBuilder::new().create::<ipc::Service>().unwrap();
    let service = node
        .service_builder(&name.as_str().try_into().unwrap())
        .publish_subscribe::<Blob<N>>()
        .max_publishers(1)
        .max_subscribers(1)
        .subscriber_max_buffer_size(1)
        .history_size(0)
        .create()
        .unwrap();
    let publisher = service
        .publisher_builder()
        .max_loaned_samples(1)
        .create()
        .unwrap();
    let received = Arc::new(AtomicU64::new(0));
    let ready = Arc::new(AtomicU64::new(0));
    let (r2, ready2) = (received.clone(), ready.clone());
    let sub_name = name.clone();
    let reader = std::thread::spawn(move || {
        let node = NodeBuilder::new().create::<ipc::Service>().unwrap();
        let service = node
            .service_builder(&sub_name.as_str().try_into().unwrap())
            .publish_subscribe::<Blob<N>>()
            .open()
            .unwrap();
        let sub = service.subscriber_builder().create().unwrap();
        ready2.store(1, Ordering::SeqCst);
        let mut lat = Vec::with_capacity(SAMPLES);
        while lat.len() < SAMPLES {
            if let Some(s) = sub.receive().unwrap() {
                let now = epoch.elapsed().as_nanos() as u64;
                lat.push(now - s.payload().stamp_ns);
                r2.fetch_add(1, Ordering::SeqCst);
            }
        }
        lat
    });
    while ready.load(Ordering::SeqCst) == 0 {
        std::hint::spin_loop();
    }
    std::thread::sleep(Duration::from_millis(20));
    for i in 0..SAMPLES as u64 {
        let mut sample = publisher.loan_uninit().unwrap();
        let p = sample.payload_mut().as_mut_ptr();
        // SAFETY: the payload is plain bytes; the stamp is written, the rest zeroed once per
        // sample (a producer fills its map in place anyway, before this point).
        let sample = unsafe {
            std::ptr::addr_of_mut!((*p).stamp_ns).write(epoch.elapsed().as_nanos() as u64);
            if i == 0 {
                std::ptr::addr_of_mut!((*p).bytes).write_bytes(0, 1);
            }
            sample.assume_init()
        };
        sample.send().unwrap();
        while received.load(Ordering::SeqCst) <= i {
            std::hint::spin_loop();
        }
    }
    reader.join().unwrap()
}

fn unix_socket<const N: usize>(epoch: Instant) -> Vec<u64> {
    let (mut tx, mut rx) = UnixStream::pair().unwrap();
    let received = Arc::new(AtomicU64::new(0));
    let r2 = received.clone();
    let reader = std::thread::spawn(move || {
        let mut buf = vec![0u8; N + 8];
        let mut lat = Vec::with_capacity(SAMPLES);
        for _ in 0..SAMPLES {
            rx.read_exact(&mut buf).unwrap();
            let now = epoch.elapsed().as_nanos() as u64;
            let stamp = u64::from_le_bytes(buf[..8].try_into().unwrap());
            lat.push(now - stamp);
            r2.fetch_add(1, Ordering::SeqCst);
        }
        lat
    });
    let mut msg = vec![1u8; N + 8];
    for i in 0..SAMPLES as u64 {
        msg[..8].copy_from_slice(&(epoch.elapsed().as_nanos() as u64).to_le_bytes());
        tx.write_all(&msg).unwrap();
        while received.load(Ordering::SeqCst) <= i {
            std::hint::spin_loop();
        }
    }
    reader.join().unwrap()
}

fn row<const N: usize>(epoch: Instant) {
    let (i50, i90, i99) = percentiles(iceoryx::<N>(epoch));
    let (u50, u90, u99) = percentiles(unix_socket::<N>(epoch));
    println!(
        "| {:>5} KiB | {i50:>7.1} / {i90:>7.1} / {i99:>7.1} | {u50:>8.1} / {u90:>8.1} / {u99:>8.1} | {:>6.1}× |",
        N / 1024,
        u50 / i50
    );
}

fn main() {
    set_log_level(LogLevel::Error);
    let epoch = Instant::now();
    println!("map publish → receive latency, µs (p50 / p90 / p99), {SAMPLES} maps per size");
    println!("| map size | iceoryx2 zero-copy | Unix socket (copy) | p50 ratio |");
    println!("|---:|---:|---:|---:|");
    row::<{ 64 * 1024 }>(epoch);
    row::<{ 256 * 1024 }>(epoch);
    row::<{ 1024 * 1024 }>(epoch);
    row::<{ std::mem::size_of::<fitam_ipc::FusedMapMsg>() }>(epoch);
    row::<{ 4 * 1024 * 1024 }>(epoch);
}
