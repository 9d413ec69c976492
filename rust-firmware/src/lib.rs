//! What a Rust firmware that depends on betafit looks like: `no_std`, its own
//! `#[panic_handler]` (as panic-halt or panic-probe would bring), and
//! `betafit = { default-features = false }`. It runs one posterior update on a
//! 5 x 5 world and prints the summary through the C firmware's semihosting
//! output (`examples_c/firmware/out.c`); `tests/rust_firmware.rs` links it into
//! an image for the mps2-an386 Cortex-M4F, runs it under QEMU and compares the
//! numbers with the same update run on the host.
#![no_std]

mod update;

use core::fmt::Write;

extern "C" {
    fn out_str(s: *const u8);
    fn semihost_exit(status: u32);
}

/// Formats into a fixed buffer and hands each line to `out_str`.
struct Out {
    buf: [u8; 128],
    len: usize,
}

impl Out {
    fn flush(&mut self) {
        self.buf[self.len] = 0;
        // SAFETY: the buffer is NUL-terminated and outlives the call.
        unsafe { out_str(self.buf.as_ptr()) };
        self.len = 0;
    }
}

impl Write for Out {
    fn write_str(&mut self, s: &str) -> core::fmt::Result {
        for &b in s.as_bytes() {
            if self.len + 1 == self.buf.len() {
                self.flush();
            }
            self.buf[self.len] = b;
            self.len += 1;
        }
        Ok(())
    }
}

/// Exits through semihosting with the status: 101 marks a panic.
#[panic_handler]
fn panic(_: &core::panic::PanicInfo<'_>) -> ! {
    // SAFETY: a plain call into the firmware's startup code.
    unsafe { semihost_exit(101) };
    loop {
        core::hint::spin_loop();
    }
}

/// Called by `startup.c` after the FPU, `.data` and `.bss` are set up; its
/// return value is QEMU's exit status (0: the update succeeded).
#[no_mangle]
pub extern "C" fn main() -> i32 {
    let mut out = Out {
        buf: [0; 128],
        len: 0,
    };
    let status = match run(&mut out) {
        Ok(()) => 0,
        Err(e) => {
            let _ = writeln!(out, "error: {e}");
            1
        }
    };
    out.flush();
    status
}

fn run(out: &mut Out) -> Result<(), betafit::Error> {
    let s = update::one_update()?;
    let _ = writeln!(
        out,
        "rust-firmware: entropy {:.6} map {} mean {:.6} {:.6} {:.6} {:.6}",
        s.entropy, s.map, s.mean.x, s.mean.y, s.mean.z, s.mean.w
    );
    Ok(())
}
