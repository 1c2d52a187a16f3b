/*
 * Compatibility include for the paper's design: the runtime API is generated per design into its
 * folder as <prefix>_runtime.h (hqsym's own: generated/hqsym_runtime.h). Put that folder on the
 * include path too.
 */
#include "hqsym_runtime.h"
