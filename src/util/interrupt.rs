//! The process's Ctrl-C (and SIGTERM) flag: set by the signal handler, polled by every loop
//! that may run long (episodes, fits, training, the real arm's reset waiting for a person).

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, OnceLock};

/// The flag, with the handler installed on first use.
pub fn flag() -> Arc<AtomicBool> {
    static FLAG: OnceLock<Arc<AtomicBool>> = OnceLock::new();
    FLAG.get_or_init(|| {
        let flag = Arc::new(AtomicBool::new(false));
        let handler_flag = flag.clone();
        if let Err(error) = ctrlc::set_handler(move || handler_flag.store(true, Ordering::SeqCst)) {
            tracing::warn!(
                "cannot install the Ctrl-C handler ({error}); Ctrl-C will kill the process"
            );
        }
        flag
    })
    .clone()
}
