-- mc_rotate: the rotation shared by mc_park and mc_ipark (the twin of
-- firmware_model/fpga/_rotate.py::rotate).
--
--   inverse_g = false (Park, rotation by -theta):  u = x cos + y sin,  v = y cos - x sin
--   inverse_g = true  (inverse Park, by +theta):   u = x cos - y sin,  v = y cos + x sin
--
-- Scaling and overflow: four exact products (x_fmt_g times sin/cos of
-- mc_fmt_sin_cos_c); each output their exact sum or difference rounded once
-- (HALF_UP) to r_fmt_g, then SAT.
--
-- Timing (the contract of firmware_model/fpga/_block.py): latency 2 cycles,
-- one vector per clock.  Cycle 1: the four products (registered: the
-- multiplier outputs); cycle 2: sum/difference, rounding, saturation into
-- the output registers.  Outputs hold while out_valid = '0'.
-- Internal entity: its record generics never reach a simulator top level.

library ieee;
use ieee.std_logic_1164.all;

library work;
use work.mc_fix_pkg.all;
use work.mc_params_pkg.all;

entity mc_rotate is
  generic (
    x_fmt_g   : mc_fix_fmt_t;
    r_fmt_g   : mc_fix_fmt_t;
    inverse_g : boolean
  );
  port (
    clk       : in  std_logic;
    rst       : in  std_logic;   -- synchronous, active high
    in_valid  : in  std_logic;
    x         : in  std_logic_vector(mc_fix_width(x_fmt_g) - 1 downto 0);
    y         : in  std_logic_vector(mc_fix_width(x_fmt_g) - 1 downto 0);
    sin       : in  std_logic_vector(mc_fix_width(mc_fmt_sin_cos_c) - 1 downto 0);
    cos       : in  std_logic_vector(mc_fix_width(mc_fmt_sin_cos_c) - 1 downto 0);
    out_valid : out std_logic;
    u         : out std_logic_vector(mc_fix_width(r_fmt_g) - 1 downto 0);
    v         : out std_logic_vector(mc_fix_width(r_fmt_g) - 1 downto 0)
  );
end entity mc_rotate;

architecture rtl of mc_rotate is
  constant sc_fmt_c : mc_fix_fmt_t := mc_fmt_sin_cos_c;
  constant p_fmt_c  : mc_fix_fmt_t := mc_fix_mult_fmt(x_fmt_g, sc_fmt_c);

  subtype p_word_t is std_logic_vector(mc_fix_width(p_fmt_c) - 1 downto 0);
  subtype r_word_t is std_logic_vector(mc_fix_width(r_fmt_g) - 1 downto 0);

  signal xc_r, ys_r, yc_r, xs_r : p_word_t;
  signal v1_r                   : std_logic := '0';
  signal u_r, v_r               : r_word_t := (others => '0');
  signal v2_r                   : std_logic := '0';
begin

  p_reg : process (clk)
  begin
    if rising_edge(clk) then
      -- stage 1: exact products
      if in_valid = '1' then
        xc_r <= mc_fix_mult(x, x_fmt_g, cos, sc_fmt_c, p_fmt_c, mc_fix_rnd_floor, mc_fix_ovf_wrap);
        ys_r <= mc_fix_mult(y, x_fmt_g, sin, sc_fmt_c, p_fmt_c, mc_fix_rnd_floor, mc_fix_ovf_wrap);
        yc_r <= mc_fix_mult(y, x_fmt_g, cos, sc_fmt_c, p_fmt_c, mc_fix_rnd_floor, mc_fix_ovf_wrap);
        xs_r <= mc_fix_mult(x, x_fmt_g, sin, sc_fmt_c, p_fmt_c, mc_fix_rnd_floor, mc_fix_ovf_wrap);
      end if;
      v1_r <= in_valid;
      -- stage 2: one rounding of the exact sum, saturation
      if v1_r = '1' then
        if inverse_g then
          u_r <= mc_fix_sub(xc_r, p_fmt_c, ys_r, p_fmt_c, r_fmt_g, mc_fix_rnd_half_up, mc_fix_ovf_sat);
          v_r <= mc_fix_add(yc_r, p_fmt_c, xs_r, p_fmt_c, r_fmt_g, mc_fix_rnd_half_up, mc_fix_ovf_sat);
        else
          u_r <= mc_fix_add(xc_r, p_fmt_c, ys_r, p_fmt_c, r_fmt_g, mc_fix_rnd_half_up, mc_fix_ovf_sat);
          v_r <= mc_fix_sub(yc_r, p_fmt_c, xs_r, p_fmt_c, r_fmt_g, mc_fix_rnd_half_up, mc_fix_ovf_sat);
        end if;
      end if;
      v2_r <= v1_r;
      if rst = '1' then
        v1_r <= '0';
        v2_r <= '0';
      end if;
    end if;
  end process p_reg;

  out_valid <= v2_r;
  u         <= u_r;
  v         <= v_r;

end architecture rtl;
