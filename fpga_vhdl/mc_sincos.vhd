-- mc_sincos: sine and cosine of the electrical angle from the generated table.
--
-- Bit-true twin of firmware_model/fpga/mc_sincos.py (class mc_sincos), which
-- documents the arithmetic and its error bound; the benches prove the two
-- equal (cocotb_tests/test_mc_sincos.py).
--
--   k = theta_elec(top sin_bits bits), r = theta_elec(low bits) in (0,0,F-sin_bits)
--   sin = T(k) + (T(k+1 mod N) - T(k)) * r        T = mc_sin_table_c, N = 2**sin_bits
--   cos = T(c) + (T(c+1 mod N) - T(c)) * r,       c = k + N/4 mod N
--
-- Scaling and overflow: the step is exact in step_fmt_c (computed from the
-- table at elaboration: the narrowest signed format holding every
-- neighbour difference), the product and the sum exact; one rounding
-- (HALF_UP) to mc_fmt_sin_cos_c, then SAT.
--
-- Timing (the contract of firmware_model/fpga/_block.py): latency 5 cycles,
-- one angle per clock.  Cycle 1: the four table reads (synchronous ROM);
-- cycle 2: the table words registered (the ROM's output register); cycle 3:
-- the steps T1 - T0; cycle 4: the products step * r (one 18x18 multiplier
-- each, into its output register); cycle 5: T0 + product, rounding,
-- saturation into the output registers.
-- Outputs hold while out_valid = '0'.

library ieee;
use ieee.std_logic_1164.all;
use ieee.numeric_std.all;

library work;
use work.mc_fix_pkg.all;
use work.mc_params_pkg.all;

entity mc_sincos is
  port (
    clk        : in  std_logic;
    rst        : in  std_logic;   -- synchronous, active high
    in_valid   : in  std_logic;
    theta_elec : in  std_logic_vector(mc_fix_width(mc_fmt_theta_elec_c) - 1 downto 0);
    out_valid  : out std_logic;
    sin        : out std_logic_vector(mc_fix_width(mc_fmt_sin_cos_c) - 1 downto 0);
    cos        : out std_logic_vector(mc_fix_width(mc_fmt_sin_cos_c) - 1 downto 0)
  );
end entity mc_sincos;

architecture rtl of mc_sincos is

  -- Narrowest signed format (t_fmt.f fractional bits) holding every
  -- T(k+1 mod N) - T(k): mc_sincos.step_fmt in the model.
  function step_fmt(t : mc_sin_table_t; t_fmt : mc_fix_fmt_t) return mc_fix_fmt_t is
    variable d_v, m_v : integer := 0;
    variable bits_v   : natural := 1;
  begin
    for k in t'range loop
      d_v := to_integer(signed(t((k + 1) mod t'length))) - to_integer(signed(t(k)));
      if d_v > m_v then
        m_v := d_v;
      end if;
      if -d_v - 1 > m_v then
        m_v := -d_v - 1;
      end if;
    end loop;
    while 2 ** bits_v <= m_v loop
      bits_v := bits_v + 1;
    end loop;
    return (s => 1, i => bits_v - t_fmt.f, f => t_fmt.f);
  end function;

  constant n_c         : natural      := mc_sin_table_len_c;
  constant th_w_c      : natural      := mc_fix_width(mc_fmt_theta_elec_c);
  constant frac_bits_c : natural      := th_w_c - mc_sin_bits_c;
  constant t_fmt_c     : mc_fix_fmt_t := mc_sin_table_fmt_c;
  constant r_fmt_c     : mc_fix_fmt_t := (s => 0, i => 0, f => frac_bits_c);
  constant d_fmt_c     : mc_fix_fmt_t := step_fmt(mc_sin_table_c, t_fmt_c);
  constant p_fmt_c     : mc_fix_fmt_t := mc_fix_mult_fmt(d_fmt_c, r_fmt_c);
  constant y_fmt_c     : mc_fix_fmt_t := mc_fmt_sin_cos_c;

  subtype t_word_t is std_logic_vector(mc_fix_width(t_fmt_c) - 1 downto 0);
  subtype y_word_t is std_logic_vector(mc_fix_width(y_fmt_c) - 1 downto 0);

  subtype d_word_t is std_logic_vector(mc_fix_width(d_fmt_c) - 1 downto 0);
  subtype p_word_t is std_logic_vector(mc_fix_width(p_fmt_c) - 1 downto 0);
  subtype r_word_t is std_logic_vector(frac_bits_c - 1 downto 0);

  -- the exact product of a step and the fraction (mc_fix_mult, exact format: no rounding)
  function prod(d : d_word_t; r : r_word_t) return p_word_t is
  begin
    return mc_fix_mult(d, d_fmt_c, r, r_fmt_c, p_fmt_c, mc_fix_rnd_floor, mc_fix_ovf_wrap);
  end function;

  -- stage 1: table entries and fraction (the synchronous ROM reads)
  signal s0_r, s1_r, c0_r, c1_r     : t_word_t;
  signal r_r                        : r_word_t;
  signal v1_r                       : std_logic := '0';
  -- stage 2: the table words registered
  signal s0b_r, s1b_r, c0b_r, c1b_r : t_word_t;
  signal rb_r                       : r_word_t;
  -- stage 3: the steps
  signal ds_r, dc_r                 : d_word_t;
  signal s0c_r, c0c_r               : t_word_t;
  signal rc_r                       : r_word_t;
  -- stage 4: the products
  signal ps_r, pc_r                 : p_word_t;
  signal s0d_r, c0d_r               : t_word_t;
  signal v_r                        : std_logic_vector(2 to 4) := (others => '0');
  -- stage 5: outputs
  signal sin_r, cos_r               : y_word_t := (others => '0');
  signal v2_r                       : std_logic := '0';

begin

  assert mc_fmt_theta_elec_c.s = 0 and mc_fmt_theta_elec_c.i = 0 and frac_bits_c >= 1
         and n_c = 2 ** mc_sin_bits_c
    report "mc_sincos: theta_elec must be (0,0,F) with F > sin_bits, sin_table 2**sin_bits entries"
    severity failure;

  p_reg : process (clk)
    variable k_v, c_v : natural range 0 to n_c - 1;
  begin
    if rising_edge(clk) then
      -- stage 1
      if in_valid = '1' then
        k_v  := to_integer(unsigned(theta_elec(th_w_c - 1 downto frac_bits_c)));
        c_v  := (k_v + n_c / 4) mod n_c;
        s0_r <= mc_sin_table_c(k_v);
        s1_r <= mc_sin_table_c((k_v + 1) mod n_c);
        c0_r <= mc_sin_table_c(c_v);
        c1_r <= mc_sin_table_c((c_v + 1) mod n_c);
        r_r  <= theta_elec(frac_bits_c - 1 downto 0);
      end if;
      v1_r <= in_valid;
      -- stages 2-4 load only with their valid bit (clock enables: an idle stage holds,
      -- and a simulator does not re-evaluate its arithmetic every clock)
      -- stage 2: the words registered
      if v1_r = '1' then
        s0b_r <= s0_r;
        s1b_r <= s1_r;
        c0b_r <= c0_r;
        c1b_r <= c1_r;
        rb_r  <= r_r;
      end if;
      -- stage 3: the exact steps T1 - T0
      if v_r(2) = '1' then
        ds_r  <= mc_fix_sub(s1b_r, t_fmt_c, s0b_r, t_fmt_c, d_fmt_c, mc_fix_rnd_floor, mc_fix_ovf_wrap);
        dc_r  <= mc_fix_sub(c1b_r, t_fmt_c, c0b_r, t_fmt_c, d_fmt_c, mc_fix_rnd_floor, mc_fix_ovf_wrap);
        s0c_r <= s0b_r;
        c0c_r <= c0b_r;
        rc_r  <= rb_r;
      end if;
      -- stage 4: the exact products
      if v_r(3) = '1' then
        ps_r  <= prod(ds_r, rc_r);
        pc_r  <= prod(dc_r, rc_r);
        s0d_r <= s0c_r;
        c0d_r <= c0c_r;
      end if;
      v_r   <= v1_r & v_r(2 to 3);
      -- stage 5: T0 + product, one rounding, saturation
      if v_r(4) = '1' then
        sin_r <= mc_fix_add(s0d_r, t_fmt_c, ps_r, p_fmt_c, y_fmt_c, mc_fix_rnd_half_up, mc_fix_ovf_sat);
        cos_r <= mc_fix_add(c0d_r, t_fmt_c, pc_r, p_fmt_c, y_fmt_c, mc_fix_rnd_half_up, mc_fix_ovf_sat);
      end if;
      v2_r <= v_r(4);
      if rst = '1' then
        v1_r <= '0';
        v_r  <= (others => '0');
        v2_r <= '0';
      end if;
    end if;
  end process p_reg;

  out_valid <= v2_r;
  sin       <= sin_r;
  cos       <= cos_r;

end architecture rtl;
