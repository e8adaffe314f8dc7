// ptframes — umbrella header. See README.md for the library overview.
#pragma once

#include "ptframes/bind_io.h"
#include "ptframes/bind_table.h"
#include "ptframes/cage.h"
#include "ptframes/deformer.h"
#include "ptframes/error.h"
#include "ptframes/frame.h"
#include "ptframes/limit_surface.h"
#include "ptframes/span.h"
