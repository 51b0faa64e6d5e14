//! A ROS 2 message whose length prefixes claim more than it holds is
//! refused without allocating what they claim (regression: the `cdr`
//! crate's string reader allocated and zeroed the length it was given,
//! 4 GiB for a 30-byte Odometry, before it checked it).

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use homeseek_agent::ros2_msgs::{decode, CompressedImage, Image, Odometry};

/// The system allocator, keeping the largest single allocation asked for.
struct Largest;

static LARGEST: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Largest {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        LARGEST.fetch_max(layout.size(), Ordering::Relaxed);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        LARGEST.fetch_max(new_size, Ordering::Relaxed);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static ALLOC: Largest = Largest;

#[test]
fn regression_length_prefixes_larger_than_the_message_allocate_nothing_large() {
    // Header: stamp, then a frame_id that claims 4 GiB.
    let mut huge_string = vec![0, 1, 0, 0, 1, 0, 0, 0, 2, 0, 0, 0, 0xff, 0xff, 0xff, 0xff];
    huge_string.extend_from_slice(&[b'x'; 14]);
    // An Image whose data claims 4 GiB after a valid header and size.
    let mut huge_data = vec![0, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0];
    huge_data.extend_from_slice(&[1, 0, 0, 0, 1, 0, 0, 0]); // height, width
    huge_data.extend_from_slice(&[5, 0, 0, 0]);
    huge_data.extend_from_slice(b"rgb8\0");
    huge_data.extend_from_slice(&[0, 0, 0]); // is_bigendian + padding
    huge_data.extend_from_slice(&[3, 0, 0, 0]); // step
    huge_data.extend_from_slice(&[0xff, 0xff, 0xff, 0xff]);
    huge_data.extend_from_slice(&[7; 8]);
    LARGEST.store(0, Ordering::Relaxed);
    assert!(decode::<Odometry>(&huge_string, "nav_msgs/msg/Odometry").is_err());
    assert!(decode::<CompressedImage>(&huge_string, "sensor_msgs/msg/CompressedImage").is_err());
    assert!(decode::<Image>(&huge_data, "sensor_msgs/msg/Image").is_err());
    let largest = LARGEST.load(Ordering::Relaxed);
    assert!(
        largest <= 1 << 20,
        "decoding 30-byte messages allocated {largest} bytes at once"
    );
}
