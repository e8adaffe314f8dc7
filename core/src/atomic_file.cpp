#include "atomic_file.h"

#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <vector>

#include "make_error.h"
#include "ptframes/error.h"

namespace ptf::detail {

void write_file_atomically(const std::string& path,
                           const std::function<void(std::ostream&)>& write) {
  std::vector<char> tmpl(path.begin(), path.end());
  const char suffix[] = ".tmp-XXXXXX";
  tmpl.insert(tmpl.end(), suffix, suffix + sizeof suffix);  // includes the terminating NUL
  const int fd = mkstemp(tmpl.data());
  if (fd < 0) throw make_error(ErrorCode::Io, "cannot write '", path, "': ", std::strerror(errno));
  fchmod(fd, 0644);  // mkstemp creates 0600; outputs are ordinary files
  close(fd);
  const std::string tmp(tmpl.data());
  try {
    {
      std::ofstream os(tmp, std::ios::binary | std::ios::trunc);
      if (!os) throw make_error(ErrorCode::Io, "cannot write '", path, "'");
      write(os);
      os.flush();
      if (!os) throw make_error(ErrorCode::Io, "writing '", path, "' failed (disk full?)");
    }
    if (std::rename(tmp.c_str(), path.c_str()) != 0)
      throw make_error(ErrorCode::Io, "cannot move the new file to '", path,
                       "': ", std::strerror(errno));
  } catch (...) {
    std::remove(tmp.c_str());
    throw;
  }
}

}  // namespace ptf::detail
