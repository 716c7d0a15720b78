-- mc_axes_pkg: the axis-select port of the blocks one instance time-shares
-- over several drive axes (generic axes_g of mc_encoder, mc_current_pi,
-- mc_current_loop).  The axis is an unsigned code 0 .. axes_g - 1 sampled
-- with in_valid; each stateful block keeps one state bank per axis.

library ieee;
use ieee.std_logic_1164.all;

package mc_axes_pkg is
  -- bits of the axis code: ceil(log2(axes)), at least 1 (a port is never null)
  function mc_axis_width(axes : positive) return positive;
end package mc_axes_pkg;

package body mc_axes_pkg is
  function mc_axis_width(axes : positive) return positive is
    variable w : positive := 1;
  begin
    while 2 ** w < axes loop
      w := w + 1;
    end loop;
    return w;
  end function;
end package body mc_axes_pkg;
